"""Keys of a run's config that its algorithm never reads, when the run's caller set them.

One config serves every algorithm, so some keys mean nothing to some of them: CPPO-PID
(``algo.loss=cppo_pid``) has no replay buffer, no random warm-up, no target networks, no
entropy temperature and no exploration shift; an algorithm with ``algo.exploration.mode=none``
(TQC-Lag, SAC-Lag, CAL, CPPO-PID) has no exploration shift and no δ to adapt. Such a key set
on the command line or by the chosen preset changes nothing, which the user should be told
rather than left to find out: :func:`unused_settings` lists them and ``train_coxq`` logs the
list as a warning before training starts. Keys left at their defaults are never listed (every
default of an unread key would be noise). Keys whose values would make an algorithm train
something else are refused by :func:`~coxq_torchrl.configs.validation.validate_config`
instead (e.g. ``collector.warmup_frames`` or ``replay.cost_priority`` set on the command line
with ``algo=cppo_pid``).

Examples:
    >>> cfg = {"algo": {"name": "cppo_pid", "loss": "cppo_pid",
    ...                 "exploration": {"mode": "none"}}}
    >>> unused_settings(cfg, ["replay.memmap=true", "frames=2000"], preset=None)
    ['replay.memmap=true (command line)']
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

from omegaconf import OmegaConf

from coxq_torchrl.configs import CONFIG_DIR

__all__ = ["ON_POLICY_UNREAD", "EXPLORATION_UNREAD", "unread_keys", "unused_settings"]

# Keys (or sections) the on-policy loop never reads: its learner is PPO's networks, the PID
# Lagrangian and the optimisers of optim.lr_actor and optim.lr_critic, on rollouts it drops.
ON_POLICY_UNREAD = (
    "algo.cost_floor",
    "algo.shield",
    "collector.warmup_frames",
    "collector.compile_policy",
    "optim.utd",
    "optim.lr_cost_critic",
    "optim.lr_alpha",
    "optim.lr_lambda",
    "optim.tau",
    "optim.policy_delay",
    "optim.lambda_frozen_updates",
    "optim.compile",
    "optim.precision",
    "optim.cudagraphs",
    "replay",
    "checkpoint.replay_buffer",
    "algo.num_qvalue_nets",
    "algo.num_quantiles",
    "algo.top_quantiles_to_drop_per_net",
    "algo.bottom_cost_quantiles_to_drop_per_net",
    "algo.cvar_fraction",
    "algo.cost_target_action",
    "algo.penalty_coef",
    "algo.penalty_weight",
    "algo.multiplier",
    "algo.lambda_init",
    "algo.lambda_max",
    "algo.q_cost_limit",
    "algo.log_lambda_min",
    "algo.cost_target_clamp",
    "algo.alpha_init",
    "algo.fixed_alpha",
)

# With algo.exploration.mode=none the policy acts as it is: every exploration option but the
# mode is unread (budget.enabled=true is refused with mode none).
EXPLORATION_UNREAD = tuple(
    f"algo.exploration.{key}"
    for key in (
        "beta_r", "beta_c", "delta", "mgda", "rising_step", "rectify", "rectify_coef",
        "cap_bound", "cap_limit", "bounds_std", "reward_ub_spread", "reward_ub_fraction",
        "cost_lb_tail", "cost_lb_fraction", "budget",
    )
)


def unread_keys(cfg: Mapping[str, Any]) -> tuple[str, ...]:
    """The dotted keys (a section stands for every key in it) that the algorithm of ``cfg``
    (a composed or validated config) never reads."""
    algo = cfg["algo"]
    unread: tuple[str, ...] = ()
    if algo["loss"] == "cppo_pid":
        unread += ON_POLICY_UNREAD
    if algo["exploration"]["mode"] == "none":
        unread += EXPLORATION_UNREAD
    return unread


def _is_under(key: str, sections: Sequence[str]) -> bool:
    return any(key == s or key.startswith(s + ".") for s in sections)


def _preset_settings(preset: str) -> dict[str, str]:
    """The leaf keys ``preset/<preset>.yaml`` sets, with their values as the command line
    would write them (``true``, ``[64, 64]``)."""
    tree = OmegaConf.to_container(OmegaConf.load(CONFIG_DIR / "preset" / f"{preset}.yaml"))
    out: dict[str, str] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            out[prefix.rstrip(".")] = node if isinstance(node, str) else json.dumps(node)

    walk({k: v for k, v in (tree or {}).items() if k != "defaults"}, "")
    return out


def unused_settings(
    cfg: Mapping[str, Any], overrides: Sequence[str], preset: str | None
) -> list[str]:
    """``key=value (source)`` for each key the command line or the preset sets that the
    algorithm of ``cfg`` never reads, command line first.

    Args:
        cfg: the run's config (composed or validated).
        overrides: the command line's overrides (hydra's ``overrides.task``, ``key=value``).
        preset: the chosen ``preset`` group option (``None`` or ``"none"``: no preset).
    """
    unread = unread_keys(cfg)
    found: dict[str, str] = {}
    for override in overrides:
        key, sep, value = override.lstrip("+~").partition("=")
        if sep and _is_under(key, unread):
            found[key] = f"{key}={value} (command line)"
    if preset and preset != "none":
        for key, value in _preset_settings(preset).items():
            if key not in found and _is_under(key, unread):
                found[key] = f"{key}={value} (preset={preset})"
    return list(found.values())


def unused_settings_warning(
    cfg: Mapping[str, Any], overrides: Sequence[str], preset: str | None
) -> str | None:
    """The warning ``train_coxq`` logs for :func:`unused_settings` (``None``: nothing unused)."""
    unused = unused_settings(cfg, overrides, preset)
    if not unused:
        return None
    algo = cfg["algo"]
    return (
        f"algo={algo['name']} (algo.loss={algo['loss']}, algo.exploration.mode="
        f"{algo['exploration']['mode']}) does not read {len(unused)} key(s) set for this run, "
        f"so they change nothing: {', '.join(unused)}"
    )
