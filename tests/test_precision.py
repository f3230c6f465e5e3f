"""precision="auto": the decision from the CPU's flags or a timing, its cache, overrides and records."""

import pytest
import torch as th
from conftest import tiny_pearl_kwargs

from sb3_pearl import PEARL
from sb3_pearl.pearl import precision as precision_module
from sb3_pearl.pearl.precision import choose_precision, cpu_flags


@pytest.fixture(autouse=True)
def fresh_cache():
    choose_precision.cache_clear()
    yield
    choose_precision.cache_clear()


def fake_timing(monkeypatch, fp32: float, bf16: float) -> list:
    calls = []

    def timing(device, input_dim, net_arch, batch):
        calls.append((input_dim, net_arch, batch))
        return {"fp32": fp32, "bf16": bf16}

    monkeypatch.setattr(precision_module, "time_forward_backward", timing)
    return calls


def test_cpu_flags_are_read_from_cpuinfo(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nmodel name\t: Test CPU\nflags\t\t: fpu avx2 amx_bf16\n\nflags : other\n")
    assert cpu_flags(cpuinfo) == {"fpu", "avx2", "amx_bf16"}
    assert precision_module.cpu_model_name(cpuinfo) == "Test CPU"
    assert cpu_flags(tmp_path / "missing") is None


def test_auto_takes_fp32_without_timing_on_a_cpu_without_bf16_units(monkeypatch):
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: frozenset({"avx2", "avx512f"}))
    calls = fake_timing(monkeypatch, fp32=1.0, bf16=0.1)
    choice = choose_precision(th.device("cpu"), 10, (16, 16), 64)
    assert choice.precision == "fp32" and "no bf16 units" in choice.reason
    assert calls == []


@pytest.mark.parametrize(
    ("flags", "bf16_seconds", "expected"),
    [
        (frozenset({"avx512_bf16"}), 0.5, "bf16"),  # units present and faster
        (frozenset({"amx_bf16"}), 0.95, "fp32"),  # units present, but not 1.1 x faster for these shapes
        (None, 0.5, "bf16"),  # flags unreadable: the timing decides
    ],
)
def test_auto_times_the_critic_shapes_where_bf16_may_be_faster(monkeypatch, flags, bf16_seconds, expected):
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: flags)
    calls = fake_timing(monkeypatch, fp32=1.0, bf16=bf16_seconds)
    assert choose_precision(th.device("cpu"), 10, (16, 16), 64).precision == expected
    choose_precision(th.device("cpu"), 10, (16, 16), 64)
    assert calls == [(10, (16, 16), 64)], "timed once per process and shape"


def test_the_timing_runs_and_leaves_the_global_random_state_alone():
    state = th.get_rng_state()
    seconds = precision_module.time_forward_backward(th.device("cpu"), 8, (16,), 32, repeats=1)
    assert set(seconds) == {"fp32", "bf16"} and all(value > 0 for value in seconds.values())
    assert th.equal(th.get_rng_state(), state)


def test_pearl_resolves_auto_for_its_own_shapes_and_keeps_explicit_values(monkeypatch, point_env):
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: frozenset({"amx_bf16"}))
    calls = fake_timing(monkeypatch, fp32=1.0, bf16=0.5)
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    assert model.precision == "bf16" and "faster" in model.precision_reason
    # Point robot: 2-d observations and actions; tiny nets [16, 16]; meta-batch 2 x batch 8.
    assert calls == [(4, (16, 16), 16)]
    for explicit in ("fp32", "bf16"):
        model = PEARL("ContextPolicy", point_env, precision=explicit, **tiny_pearl_kwargs())
        assert model.precision == explicit and model.precision_reason == "set explicitly"


def test_the_resolved_precision_is_saved_and_auto_on_load_decides_again(monkeypatch, point_env, tmp_path):
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: frozenset({"amx_bf16"}))
    fake_timing(monkeypatch, fp32=1.0, bf16=0.5)
    PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs()).save(tmp_path / "model")
    assert PEARL.load(tmp_path / "model").precision == "bf16"
    monkeypatch.setattr(precision_module, "cpu_flags", lambda: frozenset({"avx2"}))
    choose_precision.cache_clear()  # as on another machine
    assert PEARL.load(tmp_path / "model", precision="auto").precision == "fp32"


@pytest.mark.skipif(cpu_flags() is None, reason="needs /proc/cpuinfo")
def test_auto_follows_this_machines_cpu_flags(point_env):
    has_units = bool(cpu_flags() & set(precision_module.BF16_CPU_FLAGS))
    model = PEARL("ContextPolicy", point_env, **tiny_pearl_kwargs())
    if has_units:
        assert "x faster" in model.precision_reason, "decided by timing the critic's shapes"
    else:
        assert model.precision == "fp32" and "no bf16 units" in model.precision_reason
