"""``coxq-demo``: build a safe task and report a random policy's episode returns and costs.

This is the quick-start job until the training script lands: it exercises the whole env layer
(task construction, cost signal, episode sums) on real MuJoCo physics.
"""

from __future__ import annotations

import argparse
import time

import torch

from coxq_torchrl.envs import available_envs, get_task, make_env
from coxq_torchrl.utils import seed_everything


def _parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="coxq-demo", description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyHopperVelocity-v1", choices=available_envs())
    parser.add_argument("--episodes", type=int, default=3, help="episodes to roll out (>= 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (>= 1)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.threads < 1:
        parser.error(f"--threads must be >= 1, got {args.threads}")
    return args


def main(argv: list[str] | None = None) -> None:
    args = _parse(argv)
    torch.set_num_threads(args.threads)
    env = make_env(args.env)
    seed_everything(args.seed, env)
    task = get_task(args.env)
    print(f"{args.env} ({task.family}): cost limit D = {task.cost_limit} per {task.horizon} steps")
    total_steps, start = 0, time.perf_counter()
    for episode in range(args.episodes):
        # A random policy; rollout stops at the episode's end (termination or truncation).
        td = env.rollout(task.horizon, break_when_any_done=True)
        last = td[..., -1]["next"]
        steps = int(last["step_count"].max())
        total_steps += td.numel()
        print(
            f"episode {episode}: length {steps:4d}  "
            f"return {last['episode_reward'].mean().item():9.2f}  "
            f"cost {last['episode_cost'].mean().item():6.1f}"
        )
    elapsed = time.perf_counter() - start
    print(f"{total_steps} steps in {elapsed:.2f} s ({total_steps / elapsed:.0f} steps/s)")
    env.close()


if __name__ == "__main__":
    main()
