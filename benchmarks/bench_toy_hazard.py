"""Env steps per second of ``ToyHazard-v0``, raw and through ``make_env``'s transforms.

Run: ``python benchmarks/bench_toy_hazard.py [--steps T] [--repeats R]``. One torch thread, so
the numbers are per core. Each measurement is ``env.rollout(T, break_when_any_done=False)``
with random actions (the ``rollout`` default), timed after a warm-up rollout; the figure is the
median over the repeats of ``batch * T / seconds``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import torch
from _rollout_rate import steps_per_second  # benchmarks/, beside this script
from torchrl.envs import EnvBase

from coxq_torchrl.envs import ToyHazardEnv, make_env

BATCHES = (1, 16, 256, 1024)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="rollout length T")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, torch.get_num_threads() = {torch.get_num_threads()}")
    print(f"rollout length T = {args.steps}, median of {args.repeats} repeats, random actions")
    variants: dict[str, Callable[[int], EnvBase]] = {
        "make_env (transformed)": lambda b: make_env("ToyHazard-v0", num_envs=b, seed=0),
        "ToyHazardEnv (raw)": lambda b: ToyHazardEnv(batch_size=[b] if b > 1 else [], seed=0),
    }
    print(f"{'env':<24}{'batch':>7}{'steps/rollout':>15}{'env steps/s':>14}")
    for label, build in variants.items():
        for batch in BATCHES:
            env = build(batch)
            rate = steps_per_second(env, batch, args.steps, args.repeats)
            print(f"{label:<24}{batch:>7}{batch * args.steps:>15}{rate:>14,.0f}")


if __name__ == "__main__":
    main()
