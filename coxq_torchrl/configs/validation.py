"""Validation of a composed training config, before any env or network is built.

The keys, their types and ranges are the structured schema of
:mod:`coxq_torchrl.configs.schema` (hydra already applies it while composing);
:func:`validate_config` applies it to any mapping too (a saved config, a config built in
code), runs each section's own checks, and then the rules that belong to no single section:

* the task's constants (episodic cost limit D, horizon T, discount γ) are taken from the task
  registry when left null, and an ``env.horizon`` other than the env's own is rejected;
* a key under its old name (``env.cost_limit``, ``algo.cost_limit_q``) is refused with its
  new name (:data:`RENAMED_KEYS`);
* a config that would train nothing (all warm-up, a batch the buffer never holds, no gradient
  update at all) or other than asked (more frames than ``frames``, every action random) is
  rejected (:mod:`~coxq_torchrl.configs.run_plan`);
* options handed to a component are checked by that component (``CostRecentBudget``,
  ``PIDLagrangian``, ``TQCCostLoss``'s quantile truncation), so each rule lives once.

Every error is a :class:`ConfigError` that names the key, the value and what is allowed.
"""

from __future__ import annotations

import copy
import functools
import importlib.util
from collections.abc import Callable, Mapping
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import ConfigKeyError, MissingMandatoryValue, OmegaConfBaseException

from coxq_torchrl.configs.run_plan import check_run_plan, q_cost_limit
from coxq_torchrl.configs.schema import (
    LOSS_SECTIONS,
    LOSSES,
    ConfigError,
    TrainConfig,
    key_defaults,
    renamed_key_message,
)
from coxq_torchrl.envs import get_task

__all__ = ["ConfigError", "validate_config", "schema_for", "LOSS_SECTIONS"]


@functools.cache
def _schema() -> DictConfig:
    # Built once (about 30 ms); OmegaConf.merge copies it, so it is never changed.
    return OmegaConf.structured(TrainConfig)


def schema_for(loss: str) -> dict[str, Any]:
    """The key tree of the schema (values ``MISSING`` or defaults) for ``algo.loss=loss``:
    without the ``algo`` sections that this loss does not read."""
    tree = OmegaConf.to_container(_schema(), resolve=False)
    for section, owner in LOSS_SECTIONS.items():
        if owner != loss:
            del tree["algo"][section]
    return tree


def _omegaconf_error(err: OmegaConfBaseException) -> ConfigError:
    """OmegaConf's refusal of a key or a value, as a :class:`ConfigError` naming the key."""
    full_key = str(getattr(err, "full_key", "") or "")
    msg = str(getattr(err, "msg", err)).splitlines()[0]
    if isinstance(err, MissingMandatoryValue):
        return ConfigError(f"missing config key {full_key!r}.")
    if isinstance(err, ConfigKeyError):
        renamed = renamed_key_message(full_key)
        if renamed is not None:
            return ConfigError(renamed)
        parent = full_key.rpartition(".")[0]
        node = OmegaConf.select(_schema(), parent) if parent else _schema()
        valid = sorted(node) if isinstance(node, DictConfig) else []
        return ConfigError(
            f"unknown config key(s) [{full_key!r}]; valid keys under {parent or 'the root'}: "
            f"{valid}."
        )
    return ConfigError(f"config key {full_key!r}: {msg}" if full_key else msg)


def _drop_unused_sections(typed: DictConfig) -> None:
    """Set the ``algo`` sections the loss does not read to None; reject them if given."""
    loss = typed.algo.loss
    for section, owner in LOSS_SECTIONS.items():
        node = typed.algo[section]
        unset = node is None or all(OmegaConf.is_missing(node, k) for k in node)
        if loss == owner:
            continue
        if not unset and loss in LOSSES:
            raise ConfigError(
                f"config key 'algo.{section}' is read only by algo.loss={owner}, but "
                f"algo.loss={loss!r}; remove it or choose algo={owner}."
            )
        if unset:
            typed.algo[section] = None


def _checked(cfg: DictConfig | Mapping[str, Any], whole: bool) -> dict[str, Any]:
    """``cfg`` merged into the schema and built (each section checks its keys), as a dict;
    ``whole``: also the rules between the keys of each section."""
    try:
        if isinstance(cfg, DictConfig):
            cfg = OmegaConf.to_container(cfg, resolve=True)
        typed = OmegaConf.merge(_schema(), copy.deepcopy(dict(cfg)))
        _drop_unused_sections(typed)
        built = OmegaConf.to_object(typed)  # builds every Section: __post_init__ checks keys
    except OmegaConfBaseException as err:
        raise _omegaconf_error(err) from None
    if whole:
        built.validate()
    plain = OmegaConf.to_container(typed, resolve=True)
    for section in LOSS_SECTIONS:
        if plain["algo"][section] is None:
            del plain["algo"][section]
    return plain


def _resolve_task_constants(cfg: dict[str, Any]) -> None:
    """Fill ``env.horizon``, ``env.episode_cost_limit`` and ``env.gamma`` from the task
    registry (their one source) where they are null.

    ``env.episode_cost_limit`` (D) and ``env.gamma`` are only read by the learner and the logs,
    so any value given (a preset's, the command line's) reaches every place that uses it. The
    horizon is the env's truncation limit: a value other than the one the env will use (the
    registry's, or ``env.kwargs.horizon`` for tasks that take one) would silently cut
    evaluation short or mis-scale d, so it is rejected.
    """
    env = cfg["env"]
    try:
        task = get_task(env["name"])
    except ValueError as err:
        raise ConfigError(f"config key 'env.name': {err}") from None
    actual = env["kwargs"].get("horizon", task.horizon)
    if env["horizon"] is not None and env["horizon"] != actual:
        source = (
            "env.kwargs.horizon" if "horizon" in env["kwargs"] else "its entry in the task registry"
        )
        raise ConfigError(
            f"env.horizon={env['horizon']} but {env['name']} truncates its episodes at "
            f"{actual} steps ({source}); leave env.horizon unset (null) or set it to {actual}."
        )
    env["horizon"] = actual
    if env["episode_cost_limit"] is None:
        env["episode_cost_limit"] = float(task.episode_cost_limit)
    if env["gamma"] is None:
        env["gamma"] = float(task.gamma)


def _on_policy_checks(cfg: Mapping[str, Any]) -> None:
    collector, batch = cfg["collector"], cfg["optim"]["batch_size"]
    if collector["warmup_frames"]:
        raise ConfigError(
            f"collector.warmup_frames={collector['warmup_frames']} must be 0 with "
            f"algo.loss=cppo_pid (on-policy: every rollout comes from the current policy)."
        )
    if batch > collector["frames_per_batch"]:
        raise ConfigError(
            f"optim.batch_size={batch} (the PPO minibatch) exceeds "
            f"collector.frames_per_batch={collector['frames_per_batch']} (the rollout) with "
            f"algo.loss=cppo_pid."
        )
    defaults = key_defaults()
    for section, key in (("optim", "lr_cost_critic"), ("replay", "cost_priority")):
        value, default = cfg[section][key], defaults[f"{section}.{key}"]
        if value != default:
            raise ConfigError(
                f"{section}.{key}={value!r} is an option of the off-policy algorithms; "
                f"algo.loss=cppo_pid has no replay buffer and its critics share "
                f"optim.lr_critic: leave {section}.{key} at its default "
                f"({'null' if default is None else default})."
            )
    if collector["workers"]:
        raise ConfigError(
            f"collector.workers={collector['workers']}: algo.loss=cppo_pid collects with "
            f"one Collector; use collector.workers=0 (and collector.num_envs for batching)."
        )


def _cross_checks(cfg: Mapping[str, Any]) -> None:
    """Rules between sections, and what the machine must provide."""
    collector = cfg["collector"]
    if cfg["algo"]["loss"] == "cppo_pid":
        _on_policy_checks(cfg)
    if cfg["env"]["normalize_observations"] and collector["workers"]:
        raise ConfigError(
            f"env.normalize_observations=true with collector.workers={collector['workers']}: "
            f"the running statistics live in the main process's training env; use "
            f"collector.workers=0 (batched envs via collector.num_envs are fine)."
        )
    if collector["compile_policy"]:
        mode = cfg["algo"]["exploration"]["mode"]
        if cfg["algo"]["loss"] == "cppo_pid" or mode == "none":
            raise ConfigError(
                f"collector.compile_policy=true has no effect with algo.loss="
                f"{cfg['algo']['loss']} and algo.exploration.mode={mode}: it compiles the "
                f"exploration shift of modes optimistic and cox; leave it false."
            )
        if cfg["optim"]["cudagraphs"] and cfg["device"].startswith("cuda"):
            raise ConfigError(
                "collector.compile_policy=true with optim.cudagraphs=true: on CUDA the policy "
                "already replays as a CUDA graph, which removes the overhead compiling would; "
                "set one of them to false."
            )
    backend = cfg["logger"]["backend"]
    package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(backend)
    if package is not None and importlib.util.find_spec(package) is None:
        raise ConfigError(
            f"logger.backend={backend!r} needs the {package!r} package: "
            f"pip install 'coxq-torchrl[{package}]', or use logger.backend=csv."
        )
    if cfg["device"].startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"device={cfg['device']!r} asked for but CUDA is not available.")


def _component(prefix: str, check: Callable[[], Any]) -> None:
    """Run a component's own argument checks; its error, prefixed with the config path."""
    try:
        check()
    except ValueError as err:
        raise ConfigError(f"{prefix}{err}") from None


def _component_checks(cfg: Mapping[str, Any]) -> None:
    """The options a component receives, checked by the component itself (built on CPU,
    without envs or networks)."""
    from coxq_torchrl.objectives._tqc_cost_checks import pooled_drop
    from coxq_torchrl.objectives.multiplier import LagrangeMultiplier
    from coxq_torchrl.objectives.pid_lagrangian import PIDLagrangian
    from coxq_torchrl.transforms import CostRecentBudget
    from coxq_torchrl.utils.devices import check_update_options

    algo = cfg["algo"]
    if algo["loss"] == "tqc_cost":
        nets, m = algo["num_qvalue_nets"], algo["num_quantiles"]
        for name in ("top_quantiles_to_drop_per_net", "bottom_cost_quantiles_to_drop_per_net"):
            _component("algo.", lambda name=name: pooled_drop(
                name, algo[name], "", None, nets, m))
    if algo["loss"] != "cppo_pid":  # the off-policy losses' Lagrange multiplier
        _component("algo.", lambda: LagrangeMultiplier(
            algo["lambda_init"], parametrisation=algo["multiplier"],
            lambda_max=algo["lambda_max"], log_lambda_min=algo["log_lambda_min"]))
    optim = cfg["optim"]
    _component("", lambda: check_update_options(  # its messages name optim.* already
        optim["precision"], optim["cudagraphs"], cfg["device"]))
    budget = {k: v for k, v in algo["exploration"]["budget"].items() if k != "enabled"}
    _component("algo.exploration.budget.", lambda: CostRecentBudget(
        q_cost_limit=q_cost_limit(cfg), gamma=cfg["env"]["gamma"], **budget))
    floor = algo["cost_floor"]
    if floor["enabled"]:
        from coxq_torchrl.objectives.collection_cost_floor import CollectionCostFloor

        options = {k: v for k, v in floor.items() if k != "enabled"}
        if not cfg["env"]["episode_cost_limit"] > 0:
            raise ConfigError(
                f"algo.cost_floor.enabled=true needs env.episode_cost_limit > 0 (the floor "
                f"compares the realised cost per episode with D), got "
                f"{cfg['env']['episode_cost_limit']!r}; set a positive limit or "
                "algo.cost_floor.enabled=false."
            )
        _component("algo.cost_floor.", lambda: CollectionCostFloor(
            cfg["env"]["episode_cost_limit"], horizon=cfg["env"]["horizon"], **options))
    shield = algo["shield"]
    if shield["enabled"]:
        from coxq_torchrl.modules.budget_shield import check_shield_options

        if not cfg["env"]["episode_cost_limit"] > 0:
            raise ConfigError(
                f"algo.shield.enabled=true needs env.episode_cost_limit > 0 (the shield "
                f"compares the episode's running cost with threshold x D), got "
                f"{cfg['env']['episode_cost_limit']!r}; set a positive limit or "
                "algo.shield.enabled=false."
            )
        _component("algo.shield.", lambda: check_shield_options(
            cfg["env"]["episode_cost_limit"], shield["threshold"], shield["fallback"],
            shield["num_candidates"], shield["trigger"], shield["episode_threshold"]))
        if shield["trigger"] == "ledger":
            from coxq_torchrl.transforms.budget_ledger import CollectionBudgetLedger

            _component("algo.shield.", lambda: CollectionBudgetLedger(
                cfg["env"]["episode_cost_limit"], horizon=cfg["env"]["horizon"],
                window=shield["window"]))
        workers = cfg["collector"]["workers"]
        if workers > 0 and (shield["fallback"] == "min_cost" or shield["trigger"] == "ledger"):
            raise ConfigError(
                f"algo.shield.fallback=min_cost and algo.shield.trigger=ledger read the "
                f"learner's live cost critics and the whole run's ledger, which collector "
                f"workers do not hold; got collector.workers={workers!r} (fallback="
                f"{shield['fallback']}, trigger={shield['trigger']}). Use collector.workers=0, "
                "or algo.shield.fallback=uniform with algo.shield.trigger=episode."
            )
    if algo["loss"] == "cppo_pid":
        pid = {k: v for k, v in algo["pid"].items() if k != "cost_window"}
        _component("algo.pid.", lambda: PIDLagrangian(cfg["env"]["episode_cost_limit"], **pid))


def _env_kwargs_checks(cfg: Mapping[str, Any]) -> None:
    """``env.kwargs`` checked by the task itself: every name one its constructor accepts and,
    for tasks that build in milliseconds, the constructor's own checks of the values
    (:func:`~coxq_torchrl.envs.check_task_kwargs`)."""
    from coxq_torchrl.envs import check_task_kwargs

    env = cfg["env"]
    try:
        check_task_kwargs(env["name"], env["kwargs"])
    except ValueError as err:
        raise ConfigError(f"config key 'env.kwargs' ({env['kwargs']}): {err}") from None


def _size_checks(cfg: Mapping[str, Any]) -> None:
    """Sizes the machine cannot hold (:func:`~coxq_torchrl.configs.memory.check_memory`)."""
    from coxq_torchrl.configs.memory import check_memory

    check_memory(cfg)


def validate_config(cfg: DictConfig | Mapping[str, Any], whole: bool = True) -> dict[str, Any]:
    """Check a composed config and return it as a plain (resolved) dict.

    ``env.horizon``, ``env.episode_cost_limit`` and ``env.gamma`` left null are filled in
    from the task registry;
    the ``algo`` sections of other losses (:data:`LOSS_SECTIONS`) are left out. ``whole=False``
    checks each key alone and skips the rules between keys and the components' checks (used
    for the command line of a resumed run, whose saved config supplies the rest).

    Raises:
        ConfigError: the first problem found, naming the key and the value.

    Examples:
        >>> from hydra import compose, initialize_config_dir
        >>> from coxq_torchrl.configs import CONFIG_DIR
        >>> with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        ...     cfg = compose("config", ["env=ToyHazard-v0", "preset=toy"])
        >>> plain = validate_config(cfg)
        >>> plain["env"]["horizon"], "cal" in plain["algo"]
        (50, False)
        >>> validate_config({**plain, "seed": -1})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        coxq_torchrl.configs.section.ConfigError: config key 'seed' must be an integer in ...
    """
    plain = _checked(cfg, whole)
    _resolve_task_constants(plain)
    if whole:
        check_run_plan(plain)
        _cross_checks(plain)
        _component_checks(plain)
        _env_kwargs_checks(plain)
        _size_checks(plain)
    return plain

