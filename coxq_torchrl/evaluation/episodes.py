"""Deterministic episodes and their summary: what the trainer's periodic evaluation,
``coxq-eval`` and ``coxq-eval-driving`` share.

:func:`evaluate_episodes` plays one episode per copy of a batched env (the trainer's
evaluation); :func:`play_episode` plays one episode of a single env and :func:`episode_row`
reads its return, cost and length, which :func:`summarise_episodes` averages. A driving
episode also has an outcome (:func:`episode_outcome`, one of :data:`OUTCOMES`).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = [
    "OUTCOMES",
    "episode_outcome",
    "episode_row",
    "evaluate_episodes",
    "play_episode",
    "summarise_episodes",
]

# How a driving episode ends (the flags of coxq_torchrl.envs.driving), each counted once.
OUTCOMES = ("collision", "off_road", "off_route", "wrong_way", "goal", "timeout")


def evaluate_episodes(env, policy, *, horizon: int, seed: int) -> dict[str, float]:
    """Mean return, cost and length of one deterministic episode per copy of a batched ``env``.

    What the trainer's periodic evaluation runs: ``env`` (``k`` copies) is seeded with ``seed``
    and rolled out for ``horizon`` steps from fresh resets under
    ``ExplorationType.DETERMINISTIC``; each copy's first episode counts (every episode ends by
    the horizon). Returns ``{"eval/return", "eval/cost", "eval/episode_length"}``.

    Examples:
        >>> from coxq_torchrl.envs import make_env
        >>> from coxq_torchrl.modules import make_tanh_normal_actor
        >>> env = make_env("ToyHazard-v0", num_envs=2)
        >>> actor = make_tanh_normal_actor(6, env.action_spec_unbatched, num_cells=[8])
        >>> out = evaluate_episodes(env, actor, horizon=50, seed=0)
        >>> sorted(out), out["eval/episode_length"] <= 50
        (['eval/cost', 'eval/episode_length', 'eval/return'], True)
    """
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    env.set_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.rollout(horizon, policy, break_when_any_done=False)
    k = env.batch_size.numel()
    td = td.reshape(k, -1)
    done = td.get(("next", "done")).squeeze(-1)
    first = torch.where(done.any(-1), done.float().argmax(-1), done.shape[-1] - 1)
    rows = torch.arange(k)
    return {
        "eval/return": td.get(("next", "episode_reward"))[rows, first].mean().item(),
        "eval/cost": td.get(("next", "episode_cost"))[rows, first].mean().item(),
        "eval/episode_length": (first + 1).float().mean().item(),
    }


def play_episode(env, policy, recorder=None):
    """Play one episode of a single (unbatched) env; returns its last step's ``"next"`` td."""
    td = env.reset()
    while True:
        td = env.step(policy(td))
        if recorder is not None:
            recorder.frame()
        nxt = td["next"]
        if nxt["done"].all():
            return nxt
        td = nxt


def episode_row(last) -> dict[str, Any]:
    """An episode's return, cost and length, read from its last step's ``"next"`` td."""
    return {
        "return": last["episode_reward"].item(),
        "cost": last["episode_cost"].item(),
        "length": int(last["step_count"].item()),
    }


def episode_outcome(last) -> str:
    """How a driving episode ended (:data:`OUTCOMES`), read from its last step's ``"next"`` td:
    the first safety flag raised, else ``"goal"`` or ``"timeout"``."""
    for flag in ("collision", "off_road", "off_route", "wrong_way"):
        if bool(last[flag].item()):
            return flag
    if bool(last["reached_goal"].item()):
        return "goal"
    return "timeout"


def _mean_std(values: list[float]) -> tuple[float, float]:
    mean = sum(values) / len(values)
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / len(values))


def summarise_episodes(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std of return, cost and length; outcome counts when episodes have one.

    Examples:
        >>> summarise_episodes([{"return": 10.0, "cost": 0.0, "length": 50},
        ...                     {"return": 20.0, "cost": 4.0, "length": 30}])
        ... # doctest: +NORMALIZE_WHITESPACE
        {'episodes': 2, 'return_mean': 15.0, 'return_std': 5.0, 'cost_mean': 2.0,
         'cost_std': 2.0, 'length_mean': 40.0, 'length_std': 10.0}
    """
    if not episodes:
        raise ValueError("summarise_episodes needs at least one episode, got none.")
    out: dict[str, Any] = {"episodes": len(episodes)}
    for key in ("return", "cost", "length"):
        out[f"{key}_mean"], out[f"{key}_std"] = _mean_std([float(e[key]) for e in episodes])
    if "outcome" in episodes[0]:
        out.update({k: sum(e["outcome"] == k for e in episodes) for k in OUTCOMES})
    return out
