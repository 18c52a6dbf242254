"""Safe Navigation speed: random-action steps/s and mean reset time per task, on one core.

For each task: the gymnasium env (``gym.make("coxq/<name>")``; Safety-Gymnasium's figure is
for its gymnasium env too) stepped with uniform random actions (the default 2000 steps are two
episodes; the one reset between them is included), the mean time of ``reset()`` over many
resets (each draws a new random layout), and optionally the TorchRL env from ``make_env``
(``--torchrl``). Medians over repeats.

Safety-Gymnasium runs 300 to 600 steps/s on one core, and its resets recompile the model
(about 0.3 s, up to 1.5 s). The bar is at least 2x that rate (1200 steps/s against its upper
figure) and resets under 20 ms; the ``bar`` column says whether a task meets both. The Button
tasks are the slowest: their gremlins are welded free bodies (as in Safety-Gymnasium) whose
targets move before every physics step, and their crowded layouts take the most redraws.
Timings scale with the machine's load: the first line reports the load average.

    python benchmarks/bench_navigation.py [--steps 2000] [--resets 200] [--repeats 3]
        [--tasks PointGoal1 CarPush2] [--timestep-coxq] [--torchrl]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

from coxq_torchrl.envs import make_env
from coxq_torchrl.envs.navigation import NAVIGATION_TASKS

SAFETY_GYMNASIUM_STEPS_PER_S = 600.0  # upper end of Safety-Gymnasium's 300-600 steps/s
RESET_BAR_MS = 20.0
COXQ_TIMESTEP = {"Point": 0.005, "Car": 0.01}


def _kwargs(name: str, coxq: bool) -> dict:
    if not coxq:
        return {}
    return {"timestep": COXQ_TIMESTEP[NAVIGATION_TASKS[name]["robot"]]}


def gym_steps_per_s(name: str, steps: int, seed: int, **kwargs) -> tuple[float, float]:
    """Steps per second of wall time and per second of this process's CPU time.

    On a machine shared with other work the CPU-time rate is the one-core figure; the wall
    rate drops with the load.
    """
    env = gym.make(f"coxq/{name}", **kwargs)
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).uniform(-1, 1, size=(steps, 2)).astype(np.float32)
    start, cpu = time.perf_counter(), time.process_time()
    for a in actions:
        *_, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    env.close()
    return steps / elapsed, steps / cpu


def reset_ms(name: str, resets: int, seed: int, **kwargs) -> float:
    env = gym.make(f"coxq/{name}", **kwargs)
    env.reset(seed=seed)
    start = time.perf_counter()
    for _ in range(resets):
        env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return 1e3 * elapsed / resets


def torchrl_steps_per_s(name: str, steps: int, seed: int, **kwargs) -> float:
    env = make_env(name, seed=seed, **kwargs)
    start = time.perf_counter()
    td = env.rollout(steps, break_when_any_done=False)
    elapsed = time.perf_counter() - start
    env.close()
    return td.numel() / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--resets", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tasks", nargs="*", default=None, help="e.g. PointGoal1 CarPush2")
    parser.add_argument("--timestep-coxq", action="store_true",
                        help="use COX-Q's physics steps (Point 0.005 s, Car 0.01 s)")
    parser.add_argument("--torchrl", action="store_true", help="also time make_env's env")
    args = parser.parse_args()
    torch.set_num_threads(1)
    names = sorted(NAVIGATION_TASKS)
    if args.tasks:
        names = [n for n in names if any(t in n for t in args.tasks)]
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    print(f"load average (1, 5, 15 min): {load}")
    print(f"torch threads: {torch.get_num_threads()}, cpus: {os.cpu_count()}, steps per repeat: "
          f"{args.steps}, resets per repeat: {args.resets}, repeats: {args.repeats} (median), "
          f"physics step: {'COX-Q' if args.timestep_coxq else 'Safety-Gymnasium'} defaults")
    header = (f"| task | gym steps/s | x SG {SAFETY_GYMNASIUM_STEPS_PER_S:.0f} | "
              f"steps per CPU s | reset ms |")
    if args.torchrl:
        header += " make_env steps/s |"
    print(header + " bar |")
    print("|" + "---|" * (header.count("|")))
    all_ok = True
    for i, name in enumerate(names):
        kw = _kwargs(name, args.timestep_coxq)
        rates = [gym_steps_per_s(name, args.steps, i + r, **kw) for r in range(args.repeats)]
        sps = statistics.median(r[0] for r in rates)
        cpu_sps = statistics.median(r[1] for r in rates)
        rst = statistics.median(
            reset_ms(name, args.resets, i + r, **kw) for r in range(args.repeats)
        )
        ok = sps >= 2 * SAFETY_GYMNASIUM_STEPS_PER_S and rst < RESET_BAR_MS
        all_ok &= ok
        row = (f"| {name} | {sps:.0f} | {sps / SAFETY_GYMNASIUM_STEPS_PER_S:.1f} | "
               f"{cpu_sps:.0f} | {rst:.2f} |")
        if args.torchrl:
            trl = statistics.median(
                torchrl_steps_per_s(name, args.steps, i + r, **kw) for r in range(args.repeats)
            )
            row += f" {trl:.0f} |"
        print(row + (" met |" if ok else " NOT met |"), flush=True)
    print(f"bar (>= {2 * SAFETY_GYMNASIUM_STEPS_PER_S:.0f} steps/s and reset < "
          f"{RESET_BAR_MS:.0f} ms) met on every task: {all_ok}")


if __name__ == "__main__":
    main()
