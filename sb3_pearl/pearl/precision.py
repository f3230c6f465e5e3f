"""The number format of PEARL's gradient steps: ``precision="auto"`` picks bf16 only where it is faster.

bf16 autocast halves the cost of a matmul on hardware with bf16 units (AVX512-BF16 or AMX on x86 CPUs,
BF16 on Armv8.6, tensor cores on CUDA). Elsewhere torch still accepts it and emulates it, at about three
times the fp32 cost on an AVX-512 CPU without bf16 units. So ``auto`` decides in two steps:

1. Where the CPU's feature flags can be read (``/proc/cpuinfo``) and name no bf16 unit, fp32: emulated
   bf16 is never faster, and the flags are exact.
2. Otherwise (bf16 units present, flags unreadable, or a CUDA device) it times one forward and backward
   pass of a network with the model's own critic shapes in both formats and takes bf16 only if it is at
   least :data:`REQUIRED_SPEEDUP` times faster.

The decision is cached per process and shape, so a sweep of many models times each shape once.
"""

from __future__ import annotations

import functools
import itertools
import pathlib
import statistics
import time
from typing import NamedTuple

import torch as th
from torch import nn

PRECISIONS = ("auto", "fp32", "bf16")
# CPU feature flags (x86 ``flags``, Arm ``Features``) that mean hardware bf16 arithmetic.
BF16_CPU_FLAGS = ("avx512_bf16", "amx_bf16", "bf16")
# bf16 is taken only if it beats fp32 by this factor: a tie is not worth bf16's rounding.
REQUIRED_SPEEDUP = 1.1
CPUINFO = pathlib.Path("/proc/cpuinfo")


class PrecisionChoice(NamedTuple):
    """A resolved precision and why it was chosen (for logs and ``config.yml``)."""

    precision: str
    reason: str


def cpuinfo_field(names: tuple[str, ...], cpuinfo: pathlib.Path = CPUINFO) -> str | None:
    """The value of the first ``/proc/cpuinfo`` line whose key is one of ``names`` (None where absent)."""
    try:
        text = cpuinfo.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip().lower() in names:
            return value.strip()
    return None


def cpu_flags(cpuinfo: pathlib.Path = CPUINFO) -> frozenset[str] | None:
    """The feature flags of the first CPU (x86 ``flags``, Arm ``Features``), or None where they cannot be read."""
    flags = cpuinfo_field(("flags", "features"), cpuinfo)
    return None if flags is None else frozenset(flags.split())


def cpu_model_name(cpuinfo: pathlib.Path = CPUINFO) -> str | None:
    """The CPU's model name (None where it cannot be read), for run records."""
    return cpuinfo_field(("model name",), cpuinfo)


def time_forward_backward(
    device: th.device, input_dim: int, net_arch: tuple[int, ...], batch: int, repeats: int = 5
) -> dict[str, float]:
    """Median seconds of one forward and backward pass of an MLP ``input_dim -> net_arch -> 1`` on
    ``batch`` samples, in fp32 and under bf16 autocast (the global random state is left as it was)."""
    widths = (input_dim, *net_arch)
    layers: list[nn.Module] = []
    with th.random.fork_rng(devices=[]):  # the layers' initialisation draws from the global generator
        th.manual_seed(0)
        for in_width, out_width in itertools.pairwise(widths):
            layers += [nn.Linear(in_width, out_width), nn.ReLU()]
        network = nn.Sequential(*layers, nn.Linear(widths[-1], 1)).to(device)
        inputs = th.randn(batch, input_dim).to(device)
    medians = {}
    for precision in ("fp32", "bf16"):
        times = []
        for attempt in range(repeats + 2):  # two warm-up passes (kernel selection, allocation)
            if device.type == "cuda":
                th.cuda.synchronize(device)
            start = time.perf_counter()
            with th.autocast(device.type, dtype=th.bfloat16, enabled=precision == "bf16"):
                output = network(inputs).float()
            output.sum().backward()
            if device.type == "cuda":
                th.cuda.synchronize(device)
            if attempt >= 2:
                times.append(time.perf_counter() - start)
        medians[precision] = statistics.median(times)
    return medians


@functools.cache
def choose_precision(device: th.device, input_dim: int, net_arch: tuple[int, ...], batch: int) -> PrecisionChoice:
    """What ``precision="auto"`` resolves to for a critic ``input_dim -> net_arch`` on ``batch`` samples."""
    if device.type == "cpu":
        flags = cpu_flags()
        if flags is not None and not flags & set(BF16_CPU_FLAGS):
            return PrecisionChoice(
                "fp32", f"the CPU has no bf16 units (none of {', '.join(BF16_CPU_FLAGS)} in {CPUINFO})"
            )
    elif device.type == "cuda" and not th.cuda.is_bf16_supported():
        return PrecisionChoice("fp32", "the CUDA device does not support bf16")
    elif device.type != "cuda":
        return PrecisionChoice("fp32", f"bf16 autocast is not timed on {device.type} devices")
    seconds = time_forward_backward(device, input_dim, net_arch, batch)
    speedup = seconds["fp32"] / seconds["bf16"]
    timing = f"critic-shaped pass: fp32 {seconds['fp32'] * 1e3:.2f} ms, bf16 {seconds['bf16'] * 1e3:.2f} ms"
    if speedup >= REQUIRED_SPEEDUP:
        return PrecisionChoice("bf16", f"bf16 is {speedup:.2f} x faster ({timing})")
    return PrecisionChoice("fp32", f"bf16 is not {REQUIRED_SPEEDUP} x faster ({timing})")
