"""The typed schema of the training config: one dataclass per section, stored in hydra's
``ConfigStore`` as ``train_schema``.

``config.yaml``'s defaults list starts with ``train_schema`` (hydra's schema pattern), so the
composed config is typed: an override of a wrong type (``frames=abc``, ``algo.hidden=[1.5]``)
is refused by hydra while composing, naming the key. A key the schema lacks is refused too:
by hydra (``optim.momentum=0.9``), or, when added with ``+``, by
:func:`~coxq_torchrl.configs.validation.validate_config`, which merges any config (a composed one, a
saved one, a dict built in code) into the schema. The YAML files hold the values (and say
why); the dataclasses hold the keys, their types and their ranges. A field without a default
(``MISSING``) must be set by the YAML files; the few fields with a default
(``optim.precision``, ``optim.cudagraphs``) may be left out of them.

This module holds the root (:class:`TrainConfig`), the task's section and the algorithm's
sections; the training loop's sections (collector, optim, replay, eval, logger, checkpoint)
are in :mod:`coxq_torchrl.configs.loop_schema`.

Each section checks each of its keys when it is built (``__post_init__``, reached through
``OmegaConf.to_object``): the range or choice in the field's metadata. Its ``validate()``
checks the rules between its keys (``relations()``), e.g. ``collector.frames_per_batch`` a
multiple of ``collector.num_envs``. Rules that a component owns (the task registry,
``CostRecentBudget``, ``PIDLagrangian``, the losses' quantile truncation) and rules across
sections live in :mod:`coxq_torchrl.configs.validation`.

Examples:
    >>> from omegaconf import OmegaConf
    >>> schema = OmegaConf.structured(TrainConfig)
    >>> OmegaConf.get_type(schema.optim).__name__, schema.optim.precision
    ('OptimConfig', 'fp32')
    >>> OmegaConf.is_missing(schema.optim, "batch_size")  # set by config.yaml
    True
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, get_type_hints

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

from coxq_torchrl import _compat
from coxq_torchrl.configs.loop_schema import (
    CheckpointConfig,
    CollectorConfig,
    EvalConfig,
    LoggerConfig,
    OptimConfig,
    ReplayConfig,
)
from coxq_torchrl.configs.section import (
    ConfigError,
    Section,
    choice,
    device_name,
    hidden_sizes,
    int_or_null,
    integer,
    key,
    number,
    pair_or_null,
)

__all__ = [
    "ConfigError",
    "key_defaults",
    "TrainConfig",
    "EnvConfig",
    "AlgoConfig",
    "ExplorationConfig",
    "BudgetConfig",
    "CostFloorConfig",
    "ShieldConfig",
    "CalConfig",
    "PPOConfig",
    "PIDConfig",
    "CollectorConfig",
    "OptimConfig",
    "ReplayConfig",
    "EvalConfig",
    "LoggerConfig",
    "CheckpointConfig",
    "ALGOS",
    "LOSSES",
    "LOSS_SECTIONS",
    "SCHEMA_NAME",
    "MAX_SEED",
    "RENAMED_KEYS",
    "renamed_key_message",
    "check_override_names",
    "register_configs",
]

SCHEMA_NAME = "train_schema"
ALGOS = ("coxq", "coxq_pid", "coxq_shield", "coxq_ledger", "coxq_guard", "tqc_lag",
         "orac", "orac_authors", "sac_lag", "cal", "cppo_pid")
LOSSES = ("tqc_cost", "sac_lag", "cal", "cppo_pid")
# algo sub-sections read by one loss only: required with it, rejected with any other.
LOSS_SECTIONS: dict[str, str] = {"cal": "cal", "ppo": "cppo_pid", "pid": "cppo_pid"}
# The largest run seed: seed_everything seeds NumPy's legacy global RNG, which takes 32 bits.
MAX_SEED = 2**32 - 1

# Keys under an old name → what to write instead. "cost_limit" once named both the episodic
# limit D (env.cost_limit) and, with a suffix, the Q-scale limit d (algo.cost_limit_q); a
# number meant for one must not silently become the other.
_D_AND_D = (
    "env.episode_cost_limit is D, the limit on an episode's undiscounted cost sum; "
    "algo.q_cost_limit is d, the limit on the Q scale (null: d = (D / T) / (1 - gamma))"
)
RENAMED_KEYS: dict[str, str] = {
    "env.cost_limit": f"it is now env.episode_cost_limit ({_D_AND_D})",
    "algo.cost_limit_q": f"it is now algo.q_cost_limit ({_D_AND_D})",
    "algo.cost_limit": f"set env.episode_cost_limit or algo.q_cost_limit instead ({_D_AND_D})",
}


def renamed_key_message(key: str) -> str | None:
    """The refusal of ``key`` if it is an old name (:data:`RENAMED_KEYS`), else ``None``.

    Examples:
        >>> renamed_key_message("env.cost_limit").split(" (")[0]
        "config key 'env.cost_limit' is no longer a key: it is now env.episode_cost_limit"
        >>> renamed_key_message("env.episode_cost_limit") is None
        True
    """
    advice = RENAMED_KEYS.get(key)
    return None if advice is None else f"config key {key!r} is no longer a key: {advice}."


def check_override_names(overrides: list[str]) -> None:
    """Refuse command-line overrides (``env.cost_limit=2``, ``+env.cost_limit=2``, a sweep's
    ``env.cost_limit=1,2``, ``~env.cost_limit``) of an old key, with its new name.

    Hydra refuses an unknown key while composing, before any of the library's checks run and
    without saying what the key became; this runs on the command line first.

    Raises:
        ConfigError: the first override of a key in :data:`RENAMED_KEYS`.

    Examples:
        >>> check_override_names(["env=ToyHazard-v0", "env.episode_cost_limit=4"])
        >>> check_override_names(["-m", "+algo.cost_limit_q=0.8,1.0"])  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        coxq_torchrl.configs.section.ConfigError: override '+algo.cost_limit_q=0.8,1.0': ...
    """
    for item in overrides:
        if item.startswith("-"):  # hydra's own flags (-m, --multirun, --cfg job)
            continue
        name = item.lstrip("~+").partition("=")[0].strip()
        message = renamed_key_message(name)
        if message is not None:
            raise ConfigError(f"override {item!r}: {message}")



@dataclass
class EnvConfig(Section):
    """``env``: the task (its name is checked against the task registry) and its constants.

    ``episode_cost_limit`` (D, on an episode's undiscounted cost), ``horizon`` (T) and
    ``gamma`` (γ) left null come from the task registry.
    """

    PATH: ClassVar[str] = "env"
    name: str = key()
    episode_cost_limit: float | None = key(number(0, null=True))
    horizon: int | None = key(int_or_null)
    gamma: float | None = key(number(0, 1, hi_open=True, null=True))
    normalize_observations: bool = key()
    kwargs: dict[str, Any] = key()


@dataclass
class BudgetConfig(Section):
    """``algo.exploration.budget``: the options of ``CostRecentBudget``, which checks them."""

    PATH: ClassVar[str] = "algo.exploration.budget"
    enabled: bool = key()
    window: int = key()
    lr: float = key()
    delta_init: float = key()
    delta_max: float = key()
    delta_min: float = key()
    parametrization: str = key()
    target: float | None = key()
    step_every: int = key()


@dataclass
class ExplorationConfig(Section):
    """``algo.exploration``: the collection policy (``COXExplorationModule``) and δ's budget."""

    PATH: ClassVar[str] = "algo.exploration"
    mode: str = key(choice("none", "optimistic", "cox"))
    beta_r: float = key(number(0))
    beta_c: float = key(number(0))
    delta: float = key(number(0))
    mgda: str = key(choice("violated", "always"))
    rising_step: str = key(choice("lemma2", "zero"))
    rectify: str = key(choice("cap", "alm"))
    rectify_coef: float | None = key(number(0, null=True))
    cap_bound: str = key(choice("cvar", "mean"))
    cap_limit: float | None = key(number(0, null=True))
    bounds_std: str = key(choice("population", "sample"))
    reward_ub_spread: str = key(choice("critic_means", "per_slot"))
    reward_ub_fraction: float = key(number(0, 1, lo_open=True))
    cost_lb_tail: str = key(choice("upper", "lower"))
    cost_lb_fraction: float | None = key(number(0, 1, lo_open=True, null=True))
    budget: BudgetConfig = field(default_factory=BudgetConfig)

    def relations(self) -> None:
        if self.budget.enabled and self.mode == "none":
            raise ConfigError(
                "algo.exploration.budget.enabled=true has no effect with "
                "algo.exploration.mode=none; disable the budget or choose an exploration mode."
            )


@dataclass
class CostFloorConfig(Section):
    """``algo.cost_floor``: the options of ``CollectionCostFloor`` (a floor on λ from the
    realised collection cost), which checks them; off in the paper's algorithms."""

    PATH: ClassVar[str] = "algo.cost_floor"
    enabled: bool = key()
    kp: float = key()
    ki: float = key()
    window: int = key()
    length_window: int = key()
    release: float = key()
    lambda_max: float = key()


@dataclass
class ShieldConfig(Section):
    """``algo.shield``: the options of ``EpisodeBudgetShield`` (a fallback behaviour, uniform
    actions or the cheapest of ``num_candidates`` of them by the cost critics, where the
    episode's cost or the run's ``CollectionBudgetLedger`` says the allowance is spent), which
    checks them, and of the ledger (``window``; ``rate_after_warmup`` gives it
    ``rate_start = collector.warmup_frames``); off in the paper's algorithms."""

    PATH: ClassVar[str] = "algo.shield"
    enabled: bool = key()
    threshold: float = key()
    fallback: str = key()
    num_candidates: int = key()
    trigger: str = key()
    window: int = key()
    rate_after_warmup: bool = key()
    episode_threshold: float | None = key()


@dataclass
class CalConfig(Section):
    """``algo.cal`` (only with ``algo.loss=cal``): CAL's cost-critic ensemble and its UCB."""

    PATH: ClassVar[str] = "algo.cal"
    num_cost_qvalue_nets: int = key(integer(1))
    ucb_k: float = key(number(0))


@dataclass
class PPOConfig(Section):
    """``algo.ppo`` (only with ``algo.loss=cppo_pid``): the PPO update."""

    PATH: ClassVar[str] = "algo.ppo"
    epochs: int = key(integer(1))
    clip_epsilon: float = key(number(0, 1, lo_open=True, hi_open=True))
    target_kl: float = key(number(0, lo_open=True))
    entropy_coef: float = key(number(0))
    gae_lambda: float = key(number(0, 1))
    cost_gae_lambda: float = key(number(0, 1))
    max_grad_norm: float = key(number(0, lo_open=True))
    critic_l2: float = key(number(0))
    normalize_observations: bool = key()
    lr_decay: bool = key()
    log_std_init: float = key(number())


@dataclass
class PIDConfig(Section):
    """``algo.pid`` (only with ``algo.loss=cppo_pid``): the options of ``PIDLagrangian``,
    which checks them, and the episode window of the cost it reads."""

    PATH: ClassVar[str] = "algo.pid"
    kp: float = key()
    ki: float = key()
    kd: float = key()
    d_delay: int = key()
    p_ema: float = key()
    d_ema: float = key()
    norm: str = key()
    lambda_init: float = key()
    lambda_max: float = key()
    cost_window: int = key(integer(1))


# Critic settings that SAC-Lag and CAL fix (point critics, two for the reward).
_POINT_CRITICS = {
    "num_qvalue_nets": 2,
    "num_quantiles": 1,
    "top_quantiles_to_drop_per_net": 0,
    "bottom_cost_quantiles_to_drop_per_net": 0,
    "cvar_fraction": 1.0,
}


@dataclass
class AlgoConfig(Section):
    """``algo``: the loss, its critics and multiplier, and the exploration policy.

    ``cal``, ``ppo`` and ``pid`` are read by one loss each (:data:`LOSS_SECTIONS`): required
    with it, rejected with any other, and left out of a validated config that does not use them.
    """

    PATH: ClassVar[str] = "algo"
    name: str = key(choice(*ALGOS))
    loss: str = key(choice(*LOSSES))
    hidden: list[int] = key(hidden_sizes)
    num_qvalue_nets: int = key(integer(1))
    num_quantiles: int = key(integer(1))
    top_quantiles_to_drop_per_net: int = key(integer(0))
    bottom_cost_quantiles_to_drop_per_net: int = key(integer(0))
    cvar_fraction: float = key(number(0, 1, lo_open=True))
    cost_target_action: str = key(choice("sample", "mean"))
    penalty_coef: float = key(number(0))
    penalty_weight: str = key(choice("per_sample", "batch_mean"))
    multiplier: str = key(choice("log", "linear"))
    lambda_init: float = key(number(0))
    lambda_max: float = key(number(0, lo_open=True))
    q_cost_limit: float | None = key(number(0, null=True))
    log_lambda_min: float | None = key(number(null=True))
    cost_target_clamp: list[float] | None = key(pair_or_null)
    alpha_init: float = key(number(0, lo_open=True))
    fixed_alpha: bool = key()
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    cost_floor: CostFloorConfig = field(default_factory=CostFloorConfig)
    shield: ShieldConfig = field(default_factory=ShieldConfig)
    cal: CalConfig | None = field(default_factory=CalConfig)
    ppo: PPOConfig | None = field(default_factory=PPOConfig)
    pid: PIDConfig | None = field(default_factory=PIDConfig)

    def relations(self) -> None:
        if self.loss in ("sac_lag", "cal"):
            fixed = dict(_POINT_CRITICS)
            if self.loss == "cal":
                fixed["cost_target_action"] = "sample"  # one a' ~ π(s') for both targets
            for name, expected in fixed.items():
                if getattr(self, name) != expected:
                    raise ConfigError(
                        f"algo.{name}={getattr(self, name)!r} is fixed to {expected!r} by "
                        f"algo.loss={self.loss} (point critics, two for the reward)."
                    )
        if self.loss in ("cal", "cppo_pid") and self.exploration.mode != "none":
            raise ConfigError(
                f"algo.exploration.mode={self.exploration.mode!r}: algo.loss={self.loss} "
                f"acts with its own policy; use algo.exploration.mode=none."
            )
        if self.loss == "cppo_pid" and self.cost_floor.enabled:
            raise ConfigError(
                "algo.cost_floor.enabled=true: algo.loss=cppo_pid sets λ from its own PID "
                "controller (algo.pid); use algo.cost_floor.enabled=false."
            )
        if self.loss == "cppo_pid" and self.shield.enabled:
            raise ConfigError(
                "algo.shield.enabled=true: algo.loss=cppo_pid is on-policy (its PPO update "
                "needs the actions its own policy drew); use algo.shield.enabled=false."
            )
        if self.exploration.bounds_std == "sample" and self.num_qvalue_nets < 2:
            raise ConfigError(
                f"algo.exploration.bounds_std=sample needs algo.num_qvalue_nets >= 2, got "
                f"{self.num_qvalue_nets}."
            )


@dataclass
class TrainConfig(Section):
    """The whole training config (``config.yaml`` with its groups composed)."""

    seed: int = key(integer(0, MAX_SEED))
    device: str = key(device_name)
    threads: int = key(integer(1))
    frames: int = key(integer(1))
    env: EnvConfig = field(default_factory=EnvConfig)
    algo: AlgoConfig = field(default_factory=AlgoConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    progress_bar: bool = key()


def register_configs() -> None:
    """Store :class:`TrainConfig` as ``train_schema``, the first default of ``config.yaml``.

    ``env.kwargs`` is stored open (not in struct mode): hydra closes every mapping of the
    composed config, which would refuse the task keywords in the form the env configs show,
    ``env.kwargs={hazard_radius:0.3}``, and in ``env.kwargs.x=1`` (only ``+env.kwargs.x=1``
    would pass). Its names are checked instead against the task's constructor by
    :func:`~coxq_torchrl.configs.validation.validate_config`.
    """
    ConfigStore.instance().store(name=SCHEMA_NAME, node=_hydra_schema())


def _hydra_schema() -> Any:
    from omegaconf import OmegaConf

    schema = OmegaConf.structured(TrainConfig)
    # The node itself (its value is MISSING until the env config sets it): a flag set here
    # survives the merges of composition and hydra's set_struct on the root.
    OmegaConf.set_struct(_compat.omegaconf_node(schema.env, "kwargs"), False)
    return schema


register_configs()


@functools.cache
def key_defaults(section: type[Section] = TrainConfig, prefix: str = "") -> dict[str, Any]:
    """Dotted keys the schema gives a default (``{"optim.precision": "fp32", ...}``); cached,
    so treat the mapping as read-only.

    These are the keys a config may omit: the keys added after runs were made, whose default
    is what those runs did (``coxq-plot`` reads an older run's missing key as its default).

    Examples:
        >>> defaults = key_defaults()
        >>> defaults["optim.precision"], defaults["replay.cost_priority"]
        ('fp32', 1.0)
    """
    out: dict[str, Any] = {}
    hints = get_type_hints(section)
    for f in fields(section):
        kind = hints[f.name]
        if isinstance(kind, type) and issubclass(kind, Section):
            out.update(key_defaults(kind, f"{prefix}{f.name}."))
        elif f.default is not dataclasses.MISSING and f.default != MISSING:
            out[prefix + f.name] = f.default
    return out
