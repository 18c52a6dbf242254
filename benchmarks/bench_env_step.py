"""Steps/s of the Safe Velocity tasks: raw gymnasium env vs. the TorchRL env from make_env.

Both loops run random actions in this process, one after the other, so their ratio is the
overhead of the TorchRL layer (GymWrapper + the project's transforms). Prints medians.

    python benchmarks/bench_env_step.py [--steps 2000] [--repeats 3] [--tasks Hopper Ant]
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

from coxq_torchrl.envs import make_env
from coxq_torchrl.envs.velocity import VELOCITY_TASKS


def raw_steps_per_s(name: str, steps: int) -> float:
    env = gym.make(f"coxq/{name}")
    env.reset(seed=0)
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def torchrl_steps_per_s(name: str, steps: int) -> float:
    env = make_env(name, seed=0)
    start = time.perf_counter()
    td = env.rollout(steps, break_when_any_done=False)
    elapsed = time.perf_counter() - start
    return td.numel() / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tasks", nargs="*", default=None, help="robot names, e.g. Hopper Ant")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = sorted(VELOCITY_TASKS)
    if args.tasks:
        names = [n for n in names if any(t in n for t in args.tasks)]
    print(f"torch threads: {torch.get_num_threads()}, steps per repeat: {args.steps}, "
          f"repeats: {args.repeats} (median shown)")
    print(f"{'task':32s} {'raw gym steps/s':>16s} {'make_env steps/s':>17s} {'ratio':>6s}")
    for name in names:
        raw = statistics.median(raw_steps_per_s(name, args.steps) for _ in range(args.repeats))
        trl = statistics.median(torchrl_steps_per_s(name, args.steps) for _ in range(args.repeats))
        print(f"{name:32s} {raw:16.0f} {trl:17.0f} {trl / raw:6.2f}")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()
