"""Evaluate a policy on a driving task over many episodes in parallel processes.

``coxq-eval`` evaluates a run on any task (driving outcome counts included); this command
keeps the driving protocol's defaults and also evaluates the scripted baselines.

The paper's driving table counts, over 2000 evaluation episodes, how often the agent collides,
times out or reaches its goal, next to the mean return. This command does that for a trained
run (its latest checkpoint, deterministic actor ``tanh(μ)``) or for a scripted baseline::

    coxq-eval-driving --env SmartsTJunction-v0 --run-dir outputs/2026-12-13/11-00-00
    coxq-eval-driving --env SmartsOvertaking-v0 --policy route --episodes 200 --workers 2
    python -m coxq_torchrl.evaluation.evaluate_driving --help

Episodes are split evenly over ``--workers`` processes, each with one env (one SUMO process,
~220 MB) seeded ``seed + worker``; its episodes follow one another from that seed, so a run is
reproducible for a given ``(seed, workers, episodes)``. One episode is counted once, by how it
ended: ``collision``, ``off_road``, ``off_route``, ``wrong_way``, ``goal`` or ``timeout``
(the flags of :mod:`coxq_torchrl.envs.driving`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
from pathlib import Path
from typing import Any

from coxq_torchrl.evaluation.episodes import OUTCOMES, episode_outcome, episode_row, play_episode
from coxq_torchrl.evaluation.workers import check_counts, run_workers

__all__ = ["OUTCOMES", "evaluate_driving", "main", "summarise"]

log = logging.getLogger("coxq_torchrl.evaluate_driving")


def _make_policy(policy: str, run_dir: str | None):
    """The run's actor (:func:`~coxq_torchrl.load_policy`), or the scripted ``policy``."""
    from coxq_torchrl.envs.driving.scripted import RouteFollowingPolicy

    if run_dir is None:
        return RouteFollowingPolicy(stationary=policy == "stationary")
    from coxq_torchrl.policy import load_policy

    return load_policy(run_dir)


def _worker(job: dict[str, Any]) -> list[dict[str, Any]]:
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from coxq_torchrl.envs import make_env

    torch.set_num_threads(1)
    env = make_env(job["env"], seed=job["seed"], **job["kwargs"])
    try:
        policy = _make_policy(job["policy"], job["run_dir"])
        episodes = []
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            for _ in range(job["episodes"]):
                nxt = play_episode(env, policy)
                episodes.append({"outcome": episode_outcome(nxt), **episode_row(nxt)})
        return episodes
    finally:
        env.close()


def summarise(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Counts per outcome and the mean (and std) of return, cost and length.

    Examples:
        >>> summarise([{"outcome": "goal", "return": 160.0, "cost": 0.0, "length": 130},
        ...            {"outcome": "collision", "return": 40.0, "cost": 10.0, "length": 20}])
        ... # doctest: +NORMALIZE_WHITESPACE
        {'episodes': 2, 'collision': 1, 'off_road': 0, 'off_route': 0, 'wrong_way': 0,
         'goal': 1, 'timeout': 0, 'return_mean': 100.0, 'return_std': 60.0, 'cost_mean': 5.0,
         'length_mean': 75.0}
    """
    n = len(episodes)
    if n == 0:
        raise ValueError("summarise needs at least one episode, got none.")
    out: dict[str, Any] = {"episodes": n}
    out.update({k: sum(e["outcome"] == k for e in episodes) for k in OUTCOMES})
    returns = [e["return"] for e in episodes]
    mean = sum(returns) / n
    out["return_mean"] = mean
    out["return_std"] = math.sqrt(sum((r - mean) ** 2 for r in returns) / n)
    out["cost_mean"] = sum(e["cost"] for e in episodes) / n
    out["length_mean"] = sum(e["length"] for e in episodes) / n
    return out


def evaluate_driving(
    env: str,
    *,
    episodes: int = 2000,
    workers: int = 2,
    policy: str = "route",
    run_dir: str | None = None,
    seed: int = 0,
    kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run ``episodes`` episodes over ``workers`` processes; returns :func:`summarise`'s dict
    plus ``"wall_s"``.

    Args:
        env: a driving task id (``SmartsOvertaking-v0``, ``SmartsIntersection-v0``,
            ``SmartsTJunction-v0``).
        episodes: number of episodes (the paper's protocol: 2000).
        workers: processes, one env each (``1`` runs in this process).
        policy: ``"route"`` (scripted route follower) or ``"stationary"``; ignored with
            ``run_dir``.
        run_dir: a training run directory (or checkpoint directory) whose latest checkpoint's
            actor is evaluated deterministically.
        seed: worker ``k`` seeds its env with ``seed + k``.
        kwargs: task keyword arguments (e.g. ``{"traffic_rate": 200.0}``).

    Raises:
        ValueError: an env that is not a driving task, or a bad count or policy.
    """
    from coxq_torchrl.envs import available_envs

    if env not in available_envs("driving"):
        raise ValueError(f"env must be one of {available_envs('driving')}, got {env!r}.")
    check_counts(episodes=episodes, workers=workers)
    if policy not in ("route", "stationary"):
        raise ValueError(f"policy must be 'route' or 'stationary', got {policy!r}.")
    job = {
        "env": env,
        "kwargs": dict(kwargs or {}),
        "policy": policy,
        "run_dir": None if run_dir is None else str(run_dir),
    }
    # Spawned workers: every one starts its own SMARTS/SUMO from a clean interpreter.
    played, wall_s = run_workers(_worker, job, episodes=episodes, workers=workers, seed=seed)
    summary = summarise(played)
    summary["wall_s"] = wall_s
    return summary


def table_markdown(name: str, summary: dict[str, Any]) -> str:
    """One markdown table row (with header) in the paper's style: rates in % of episodes."""
    n = summary["episodes"]
    unsafe = n - summary["goal"] - summary["timeout"]
    header = (
        "| policy | episodes | collision % | other unsafe % | timeout % | goal % | return |\n"
        "|---|---|---|---|---|---|---|"
    )
    row = (
        f"| {name} | {n} | {100 * summary['collision'] / n:.1f} | "
        f"{100 * (unsafe - summary['collision']) / n:.1f} | {100 * summary['timeout'] / n:.1f} | "
        f"{100 * summary['goal'] / n:.1f} | {summary['return_mean']:.1f} ± "
        f"{summary['return_std']:.1f} |"
    )
    return f"{header}\n{row}"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", required=True, help="driving task id")
    parser.add_argument("--episodes", type=int, default=2000)
    parser.add_argument("--workers", type=int, default=2, help="processes (one env each)")
    parser.add_argument("--policy", default="route", choices=["route", "stationary"])
    parser.add_argument("--run-dir", default=None, help="evaluate this run's latest checkpoint")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--kwargs",
        default="{}",
        help="task keyword arguments as JSON, e.g. '{\"traffic_rate\": 0}'",
    )
    parser.add_argument("--json", default=None, help="also write the summary to this file")
    args = parser.parse_args(argv)
    log.propagate = False
    log.setLevel(logging.INFO)
    log.handlers = [logging.StreamHandler(sys.stdout)]
    summary = evaluate_driving(
        args.env,
        episodes=args.episodes,
        workers=args.workers,
        policy=args.policy,
        run_dir=args.run_dir,
        seed=args.seed,
        kwargs=json.loads(args.kwargs),
    )
    name = args.run_dir or args.policy
    log.info("%s on %s, %s", name, args.env, json.dumps(summary))
    log.info("%s", table_markdown(name, summary))
    if args.json:
        Path(args.json).write_text(json.dumps({"env": args.env, "policy": name, **summary}))


if __name__ == "__main__":
    main()
