"""What a validated config makes a run do, and the rules that reject a run that would train
nothing or other than asked.

:func:`q_cost_limit` is the limit ``d`` the learner enforces on the Q scale and
:func:`planned_updates` the gradient updates an off-policy run makes. :func:`check_run_plan`
rejects, with a :class:`~coxq_torchrl.configs.section.ConfigError` naming the keys, a config
under which no gradient update would ever happen (all warm-up, a batch the buffer never holds,
an ``optim.utd`` too small for one update) or that would collect other than ``frames``
transitions (a run that is not a whole number of batches, every action random).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from coxq_torchrl.configs.section import ConfigError
from coxq_torchrl.limits import episodic_to_q_limit

__all__ = ["check_run_plan", "planned_updates", "q_cost_limit"]


def q_cost_limit(cfg: Mapping[str, Any]) -> float:
    """``d``: ``algo.q_cost_limit`` when set, else ``(D / T) / (1 − γ)`` from the env config."""
    if cfg["algo"]["q_cost_limit"] is not None:
        return float(cfg["algo"]["q_cost_limit"])
    env = cfg["env"]
    return episodic_to_q_limit(env["episode_cost_limit"], env["horizon"], env["gamma"])


def check_run_plan(cfg: Mapping[str, Any]) -> None:
    """Reject a run that would train nothing or other than asked (``cfg``: checked key by key,
    with the task's horizon and cost limit filled in).

    Raises:
        ConfigError: the first such problem, naming the keys, their values and a fix.
    """
    _env_copies_fit(cfg)
    _trains_something(cfg)
    _trains_the_frames_asked(cfg)
    _makes_updates(cfg)


def _env_copies_fit(cfg: Mapping[str, Any]) -> None:
    """No more env copies than the run has transitions (checked first: the batch size and
    the warm-up default to multiples of ``collector.num_envs``)."""
    num_envs, frames = cfg["collector"]["num_envs"], cfg["frames"]
    if num_envs > frames:
        raise ConfigError(
            f"collector.num_envs={num_envs} > frames={frames}: one step of every env copy "
            f"would already collect more transitions than the whole run; use "
            f"collector.num_envs <= frames."
        )


def _trains_something(cfg: Mapping[str, Any]) -> None:
    """Reject settings under which no gradient update would ever happen."""
    if cfg["algo"]["loss"] == "cppo_pid":
        return  # no warm-up and no replay buffer: the rollout rules are _on_policy_checks'
    frames, batch = cfg["frames"], cfg["optim"]["batch_size"]
    warmup, size = cfg["collector"]["warmup_frames"], cfg["replay"]["size"]
    if warmup >= frames:
        raise ConfigError(
            f"collector.warmup_frames={warmup} >= frames={frames}: the whole run would be "
            f"random warm-up and nothing would be trained; lower collector.warmup_frames "
            f"below frames."
        )
    if size is not None and batch > size:
        raise ConfigError(
            f"optim.batch_size={batch} > replay.size={size}: the buffer never holds a "
            f"batch, so nothing would be trained; use optim.batch_size <= replay.size."
        )
    if batch > frames:
        raise ConfigError(
            f"optim.batch_size={batch} > frames={frames}: the buffer never holds a batch, "
            f"so nothing would be trained; use optim.batch_size <= frames."
        )


def _trains_the_frames_asked(cfg: Mapping[str, Any]) -> None:
    """Reject a ``frames`` that the collector would not train as given.

    The collector yields whole batches (rollouts, with ``algo.loss=cppo_pid``): a batch
    longer than the run, or a run that is not a whole number of batches, would collect
    other than ``frames`` transitions. Off-policy, the warm-up's random actions also come in
    whole batches (TorchRL's ``init_random_frames`` is checked at the start of each batch), so
    it lasts ``ceil(warmup_frames / frames_per_batch)`` batches; a run whose every batch falls
    in it would never act with the policy it trains.
    """
    frames, batch = cfg["frames"], cfg["collector"]["frames_per_batch"]
    on_policy = cfg["algo"]["loss"] == "cppo_pid"
    if batch > frames:
        if on_policy:
            raise ConfigError(
                f"collector.frames_per_batch={batch} > frames={frames}: algo.loss=cppo_pid "
                f"collects whole rollouts of collector.frames_per_batch transitions, so the run "
                f"would train {batch} frames, not {frames}; use collector.frames_per_batch <= "
                f"frames (a divisor of it), e.g. collector.frames_per_batch={frames}, or "
                f"frames >= {batch}."
            )
        raise ConfigError(
            f"collector.frames_per_batch={batch} > frames={frames}: the whole run would be a "
            f"single batch, collected before the first update (with "
            f"collector.warmup_frames > 0 every action of it random); use "
            f"collector.frames_per_batch <= frames (a divisor of it)."
        )
    if frames % batch:
        collected = -(-frames // batch) * batch
        below = (frames // batch) * batch
        raise ConfigError(
            f"frames={frames} is not a multiple of collector.frames_per_batch={batch}: the "
            f"collector yields whole batches, so the run would train {collected} frames, not "
            f"{frames}; use frames={below} or frames={collected}, or a "
            f"collector.frames_per_batch that divides frames."
        )
    warmup = cfg["collector"]["warmup_frames"]
    random_until = -(-warmup // batch) * batch
    if not on_policy and random_until >= frames:
        raise ConfigError(
            f"collector.warmup_frames={warmup} with collector.frames_per_batch={batch}: random "
            f"actions come in whole batches, up to frame {random_until} >= frames={frames}, "
            f"so every action of the run would be random; lower collector.warmup_frames to "
            f"at most {frames - batch} (the policy then collects the last batch at least), "
            f"or raise frames."
        )


def planned_updates(cfg: Mapping[str, Any]) -> tuple[int, int]:
    """``(updates, frames)``: the gradient updates an off-policy run makes, and the frames
    collected from the first batch after which it updates (the frames ``optim.utd`` counts).

    The trainer updates after each batch once the warm-up is over and the buffer holds
    ``optim.batch_size`` transitions, ``optim.utd`` updates per frame of the batch (the
    fraction carried to the next batch); ``cfg`` is a validated config with ``frames`` a
    multiple of ``collector.frames_per_batch``.

    Examples:
        >>> cfg = {"frames": 2000, "collector": {"frames_per_batch": 4, "warmup_frames": 1000},
        ...        "optim": {"utd": 0.0001, "batch_size": 128}, "replay": {"size": None}}
        >>> planned_updates(cfg)  # batches ending at frames 1000, 1004, ..., 2000
        (0, 1004)
    """
    frames, batch = cfg["frames"], cfg["collector"]["frames_per_batch"]
    start = max(cfg["collector"]["warmup_frames"], cfg["optim"]["batch_size"])
    first = max(1, -(-start // batch))  # the first batch (1-based) after which it updates
    counted = max(0, frames // batch - first + 1) * batch
    return math.floor(cfg["optim"]["utd"] * counted), counted


def _makes_updates(cfg: Mapping[str, Any]) -> None:
    """Reject an off-policy run whose ``optim.utd`` gives no gradient update at all."""
    if cfg["algo"]["loss"] == "cppo_pid":
        return  # one PPO update per rollout: optim.utd is not read
    updates, counted = planned_updates(cfg)
    if updates == 0:
        utd = cfg["optim"]["utd"]
        raise ConfigError(
            f"optim.utd={utd} would make 0 gradient updates: optim.utd x the {counted} frames "
            f"collected once updates start (after the warm-up, with a batch in the buffer) = "
            f"{utd * counted:.4g} < 1, and the run would finish with the initial networks; use "
            f"optim.utd >= {1 / counted:.4g} (1/{counted}) for at least one update, or more "
            f"frames."
        )
