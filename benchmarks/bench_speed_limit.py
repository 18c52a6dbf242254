"""Env steps per second of the ``SpeedLimit*-v0`` tasks, raw and through ``make_env``.

Run: ``python benchmarks/bench_speed_limit.py [--batch B] [--steps T] [--rounds R]``. One torch
thread, so the numbers are per core. Each round is ``env.rollout(T, break_when_any_done=False)``
with uniform random actions (the ``rollout`` default) on a batch of ``B`` envs, timed after a
warm-up rollout; the figure is the median over the rounds of ``B * T / seconds``.
"""

from __future__ import annotations

import argparse

import torch
from _rollout_rate import steps_per_second  # benchmarks/, beside this script

from coxq_torchrl.envs import get_task, make_env

TASKS = ("SpeedLimit1D-v0", "SpeedLimit2D-v0", "SpeedLimitChain-v0")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[256], help="batch sizes B")
    parser.add_argument("--steps", type=int, default=200, help="rollout length T")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()

    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, torch.get_num_threads() = {torch.get_num_threads()}")
    print(f"rollout length T = {args.steps}, median of {args.rounds} rounds, random actions")
    print(f"{'task':<20}{'env':<12}{'batch':>7}{'env steps/s':>14}")
    for name in TASKS:
        for batch in args.batch:
            envs = {
                "make_env": make_env(name, num_envs=batch, seed=0),
                "raw": get_task(name).build(batch_size=[batch] if batch > 1 else [], seed=0),
            }
            for label, env in envs.items():
                rate = steps_per_second(env, batch, args.steps, args.rounds)
                print(f"{name:<20}{label:<12}{batch:>7}{rate:>14,.0f}")


if __name__ == "__main__":
    main()
