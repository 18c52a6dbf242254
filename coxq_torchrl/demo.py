"""``coxq-demo``: build a safe task and report a random policy's episode returns and costs.

This is the quick-start job until the training script lands: it exercises the whole env layer
(task construction, cost signal, episode sums) on real MuJoCo physics.
"""

from __future__ import annotations

import argparse
import logging
import sys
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
    # The demo's report is its output: plain lines on stdout.
    log = logging.getLogger("coxq_torchrl.demo")
    log.propagate = False
    log.setLevel(logging.INFO)
    log.handlers = [logging.StreamHandler(sys.stdout)]
    torch.set_num_threads(args.threads)
    env = make_env(args.env)
    seed_everything(args.seed, env)
    task = get_task(args.env)
    log.info("%s (%s): episodic cost limit D = %s per %d steps", args.env, task.family,
             task.episode_cost_limit, task.horizon)
    total_steps, start = 0, time.perf_counter()
    for episode in range(args.episodes):
        # A random policy; rollout stops at the episode's end (termination or truncation).
        td = env.rollout(task.horizon, break_when_any_done=True)
        last = td[..., -1]["next"]
        steps = int(last["step_count"].max())
        total_steps += td.numel()
        log.info(
            "episode %d: length %4d  return %9.2f  cost %6.1f",
            episode, steps, last["episode_reward"].mean().item(),
            last["episode_cost"].mean().item(),
        )
    elapsed = time.perf_counter() - start
    log.info("%d steps in %.2f s (%.0f steps/s)", total_steps, elapsed, total_steps / elapsed)
    env.close()


if __name__ == "__main__":
    main()
