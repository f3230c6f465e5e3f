"""Twin critics as two modules or as one batched module (stacked weights, ``baddbmm``): forward + backward.

Measures whether batching the two Q networks of a SAC-shaped step (4096 samples, 3 x 300, 80 inputs) into
one module with stacked weights is faster than two separate MLPs, in fp32 and under bf16 autocast. The
median of ``--repeats`` timings is printed.

    python benchmarks/twin_critics.py [--repeats 15] [--threads 2]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch as th
from torch import nn
from torch.nn import functional as F

N_SAMPLES, IN_FEATURES, WIDTH = 4096, 80, 300
Forward = Callable[[th.Tensor], tuple[th.Tensor, th.Tensor]]


def separate_critics() -> tuple[list[nn.Parameter], Forward]:
    def mlp() -> nn.Sequential:
        return nn.Sequential(
            nn.Linear(IN_FEATURES, WIDTH),
            nn.ReLU(),
            nn.Linear(WIDTH, WIDTH),
            nn.ReLU(),
            nn.Linear(WIDTH, WIDTH),
            nn.ReLU(),
            nn.Linear(WIDTH, 1),
        )

    q1, q2 = mlp(), mlp()
    return [*q1.parameters(), *q2.parameters()], lambda x: (q1(x), q2(x))


def batched_critics() -> tuple[list[nn.Parameter], Forward]:
    shapes = [(IN_FEATURES, WIDTH), (WIDTH, WIDTH), (WIDTH, WIDTH), (WIDTH, 1)]
    weights = [nn.Parameter(th.randn(2, a, b) / a**0.5) for a, b in shapes]
    biases = [nn.Parameter(th.zeros(2, 1, b)) for _, b in shapes]

    def forward(x: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        hidden = th.matmul(x, weights[0]) + biases[0]
        for weight, bias in zip(weights[1:], biases[1:], strict=True):
            hidden = th.baddbmm(bias, F.relu(hidden), weight)
        return hidden[0], hidden[1]

    return weights + biases, forward


def time_forward_backward(forward: Forward, x: th.Tensor, bf16: bool, repeats: int) -> float:
    timings = []
    for _ in range(repeats + 2):
        start = time.perf_counter()
        with th.autocast("cpu", dtype=th.bfloat16, enabled=bf16):
            q1, q2 = forward(x)
        (q1.float().pow(2).mean() + q2.float().pow(2).mean()).backward()
        timings.append(time.perf_counter() - start)
    return statistics.median(timings[2:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--threads", type=int, default=None)
    args = parser.parse_args()
    if args.threads:
        th.set_num_threads(args.threads)
    x = th.randn(N_SAMPLES, IN_FEATURES)
    for bf16 in (False, True):
        for name, build in (("separate", separate_critics), ("batched", batched_critics)):
            _, forward = build()
            seconds = time_forward_backward(forward, x, bf16, args.repeats)
            print(f"{name:8s} {'bf16' if bf16 else 'fp32'}: {1000 * seconds:.1f} ms")


if __name__ == "__main__":
    main()
