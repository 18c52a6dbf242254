"""Speed of the SMARTS driving tasks with the scripted route follower: 1 env and 2 parallel.

Needs the optional extra (``pip install 'coxq-torchrl[driving]'``). Per task, in this order:

1. one env from ``make_env`` in this process, stepped by hand: construction time, first reset
   (starts SUMO), then ``--steps`` steps with ``RouteFollowingPolicy``; steps/s counts only the
   ``env.step`` calls, resets (one per finished episode) are timed apart;
2. ``env.rollout(--steps, break_when_any_done=False)`` of that same env (auto-resets included);
3. the same rollout on ``make_env(..., num_envs=2, parallel=True)`` (two worker processes, two
   SUMO): transitions/s over both envs, resets included.

    python benchmarks/bench_driving.py [--steps 1000] [--tasks TJunction Overtaking]

Runs one task at a time; at most 2 SMARTS envs (about 220 MB and one core each) at once.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from coxq_torchrl.envs import available_envs, make_env
from coxq_torchrl.envs.driving.scripted import RouteFollowingPolicy


def hand_loop(name: str, steps: int, policy) -> dict[str, float]:
    t0 = time.perf_counter()
    env = make_env(name, seed=0)
    built = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        td = env.reset()
        first_reset = time.perf_counter() - t0
        step_s, resets, episodes, unsafe, goals = 0.0, [], 0, 0, 0
        for _ in range(steps):
            t0 = time.perf_counter()
            td = env.step(policy(td))
            step_s += time.perf_counter() - t0
            nxt = td["next"]
            if nxt["done"].item():
                episodes += 1
                unsafe += int(nxt["cost"].item() > 0)
                goals += int(nxt["reached_goal"].item())
                t0 = time.perf_counter()
                td = env.reset()
                resets.append(time.perf_counter() - t0)
            else:
                td = nxt
        t0 = time.perf_counter()
        out = env.rollout(steps, policy, break_when_any_done=False)
        rollout_fps = out.numel() / (time.perf_counter() - t0)
    finally:
        env.close()
    return {
        "build_s": built,
        "first_reset_s": first_reset,
        "step_fps": steps / step_s,
        "reset_s": statistics.median(resets) if resets else float("nan"),
        "episodes": episodes,
        "unsafe": unsafe,
        "goals": goals,
        "rollout_fps": rollout_fps,
    }


def parallel_rollout(name: str, steps: int, policy, num_envs: int = 2) -> tuple[float, float]:
    t0 = time.perf_counter()
    env = make_env(name, seed=0, num_envs=num_envs, parallel=True)
    env.reset()
    built = time.perf_counter() - t0
    try:
        t0 = time.perf_counter()
        out = env.rollout(steps, policy, break_when_any_done=False)
        fps = out.numel() / (time.perf_counter() - t0)
    finally:
        env.close()
    return built, fps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="steps per measurement")
    parser.add_argument("--tasks", nargs="*", default=None, help="e.g. TJunction Overtaking")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = available_envs("driving")
    if args.tasks:
        names = [n for n in names if any(t in n for t in args.tasks)]
    policy = RouteFollowingPolicy()
    print(f"torch threads: {torch.get_num_threads()}, steps per measurement: {args.steps}")
    header = (
        f"{'task':24s} {'build s':>8s} {'1st reset s':>11s} {'step/s':>7s} {'reset s':>8s} "
        f"{'episodes (unsafe/goal)':>23s} {'rollout 1 env/s':>15s} {'rollout 2 par/s':>15s}"
    )
    print(header)
    for name in names:
        r = hand_loop(name, args.steps, policy)
        _, par_fps = parallel_rollout(name, args.steps, policy)
        episodes = f"{r['episodes']} ({r['unsafe']}/{r['goals']})"
        print(
            f"{name:24s} {r['build_s']:8.1f} {r['first_reset_s']:11.2f} {r['step_fps']:7.0f} "
            f"{r['reset_s']:8.2f} {episodes:>23s} {r['rollout_fps']:15.0f} {par_fps:15.0f}",
            flush=True,
        )


if __name__ == "__main__":  # SMARTS and ParallelEnv start processes with "spawn"
    main()
