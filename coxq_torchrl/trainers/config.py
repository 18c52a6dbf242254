"""Validation of a composed training config, before any env or network is built.

Besides each key's own range, a config that would train nothing (all warm-up, a batch the
buffer never holds) is rejected, and the task's horizon and cost limit are taken from the
task registry when the config leaves them unset (null).

The schema below lists every key of ``coxq_torchrl/configs/config.yaml`` and its groups with a
check; :func:`validate_config` rejects unknown keys (also ones added with hydra's ``+key=...``),
missing keys and bad values, with an error that names the key, the value and what is allowed.
A test keeps this schema and the YAML files in step.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping
from typing import Any

from omegaconf import DictConfig, OmegaConf

from coxq_torchrl.envs import available_envs, get_task
from coxq_torchrl.objectives.bounds import cvar_tail_size

__all__ = ["ConfigError", "validate_config", "schema_for", "SCHEMA", "LOSS_SECTIONS"]


class ConfigError(ValueError):
    """A training config key is unknown, missing or has a value outside its allowed range."""


Check = Callable[[Any], str | None]  # returns what is allowed when the value is bad


def _int(lo: int | None = None) -> Check:
    def check(v):
        if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo):
            return f"an integer >= {lo}" if lo is not None else "an integer"
        return None

    return check


def _num(lo: float | None = None, hi: float | None = None, lo_open=False, hi_open=False) -> Check:
    def check(v):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if ok and lo is not None:
            ok = v > lo if lo_open else v >= lo
        if ok and hi is not None:
            ok = v < hi if hi_open else v <= hi
        if not ok:
            left = "(" if lo_open else "["
            right = ")" if hi_open else "]"
            lo_s = "-inf" if lo is None else lo
            hi_s = "inf" if hi is None else hi
            return f"a finite number in {left}{lo_s}, {hi_s}{right}"
        return None

    return check


def _choice(*options: Any) -> Check:
    def check(v):
        return None if v in options else f"one of {list(options)}"

    return check


def _bool(v):
    return None if isinstance(v, bool) else "true or false"


def _str_or_null(v):
    return None if v is None or isinstance(v, str) else "a string or null"


def _positive_int_or_null(v):
    if v is None:
        return None
    return _int(1)(v)


def _num_or_null(lo: float | None = None, hi: float | None = None, lo_open=False) -> Check:
    inner = _num(lo, hi, lo_open=lo_open)

    def check(v):
        if v is None:
            return None
        allowed = inner(v)
        return None if allowed is None else f"null or {allowed}"

    return check


def _pair_or_null(v):
    if v is None:
        return None
    ok = (
        isinstance(v, (list, tuple))
        and len(v) == 2
        and all(_num()(x) is None for x in v)
        and v[0] <= v[1]
    )
    return None if ok else "null or a pair [lo, hi] of finite numbers with lo <= hi"


def _hidden(v):
    if isinstance(v, (list, tuple)) and v and all(
        isinstance(x, int) and not isinstance(x, bool) and x >= 1 for x in v
    ):
        return None
    return "a non-empty list of positive integers"


def _mapping(v):
    return None if isinstance(v, Mapping) else "a mapping"


def _env_name(v):
    # Read at validation time: tasks registered after import (plugins, tests) are valid too.
    return None if v in available_envs() else f"one of {available_envs()}"


def _device(v):
    if isinstance(v, str) and (v == "cpu" or v == "cuda" or v.startswith("cuda:")):
        return None
    return "'cpu', 'cuda' or 'cuda:N'"


SCHEMA: dict[str, Any] = {
    "seed": _int(0),
    "device": _device,
    "threads": _int(1),
    "frames": _int(1),
    "env": {
        "name": _env_name,
        "cost_limit": _num_or_null(0),
        "horizon": _positive_int_or_null,
        "gamma": _num(0, 1, hi_open=True),
        "normalize_observations": _bool,
        "kwargs": _mapping,
    },
    "algo": {
        "name": _choice("coxq", "tqc_lag", "orac", "orac_authors", "sac_lag", "cal", "cppo_pid"),
        "loss": _choice("tqc_cost", "sac_lag", "cal", "cppo_pid"),
        "hidden": _hidden,
        "num_qvalue_nets": _int(1),
        "num_quantiles": _int(1),
        "top_quantiles_to_drop_per_net": _int(0),
        "bottom_cost_quantiles_to_drop_per_net": _int(0),
        "cvar_fraction": _num(0, 1, lo_open=True),
        "cost_target_action": _choice("sample", "mean"),
        "penalty_coef": _num(0),
        "penalty_weight": _choice("per_sample", "batch_mean"),
        "multiplier": _choice("log", "linear"),
        "lambda_init": _num(0),
        "lambda_max": _num(0, lo_open=True),
        "cost_limit_q": _num_or_null(0),
        "log_lambda_min": _num_or_null(),
        "cost_target_clamp": _pair_or_null,
        "alpha_init": _num(0, lo_open=True),
        "fixed_alpha": _bool,
        "exploration": {
            "mode": _choice("none", "optimistic", "cox"),
            "beta_r": _num(0),
            "beta_c": _num(0),
            "delta": _num(0),
            "mgda": _choice("violated", "always"),
            "rising_step": _choice("lemma2", "zero"),
            "rectify": _choice("cap", "alm"),
            "rectify_coef": _num_or_null(0),
            "cap_bound": _choice("cvar", "mean"),
            "cap_limit": _num_or_null(0),
            "bounds_std": _choice("population", "sample"),
            "reward_ub_spread": _choice("critic_means", "per_slot"),
            "reward_ub_fraction": _num(0, 1, lo_open=True),
            "cost_lb_tail": _choice("upper", "lower"),
            "cost_lb_fraction": _num_or_null(0, 1, lo_open=True),
            "budget": {
                "enabled": _bool,
                "window": _int(1),
                "lr": _num(0, lo_open=True),
                "delta_init": _num(0, lo_open=True),
                "delta_max": _num(0, lo_open=True),
                "delta_min": _num(0),
                "parametrization": _choice("log", "linear"),
                "target": _num_or_null(0),
                "step_every": _int(1),
            },
        },
        # Sections of one loss only (LOSS_SECTIONS): CAL's ensemble, CPPO-PID's PPO and PID.
        "cal": {"num_cost_qvalue_nets": _int(1), "ucb_k": _num(0)},
        "ppo": {
            "epochs": _int(1),
            "clip_epsilon": _num(0, 1, lo_open=True, hi_open=True),
            "target_kl": _num(0, lo_open=True),
            "entropy_coef": _num(0),
            "gae_lambda": _num(0, 1),
            "cost_gae_lambda": _num(0, 1),
            "max_grad_norm": _num(0, lo_open=True),
            "critic_l2": _num(0),
            "normalize_observations": _bool,
            "lr_decay": _bool,
            "log_std_init": _num(),
        },
        "pid": {
            "kp": _num(0),
            "ki": _num(0),
            "kd": _num(0),
            "d_delay": _int(1),
            "p_ema": _num(0, 1, hi_open=True),
            "d_ema": _num(0, 1, hi_open=True),
            "norm": _choice("sum", "diff", "none"),
            "lambda_init": _num(0),
            "lambda_max": _num(0, lo_open=True),
            "cost_window": _int(1),
        },
    },
    "collector": {
        "num_envs": _int(1),
        "parallel_envs": _bool,
        "frames_per_batch": _int(1),
        "workers": _int(0),
        "warmup_frames": _int(0),
    },
    "optim": {
        "utd": _num(0, lo_open=True),
        "batch_size": _int(1),
        "lr_actor": _num(0, lo_open=True),
        "lr_critic": _num(0, lo_open=True),
        "lr_alpha": _num(0, lo_open=True),
        "lr_lambda": _num(0, lo_open=True),
        "tau": _num(0, 1, lo_open=True),
        "policy_delay": _int(1),
        "lambda_frozen_updates": _int(0),
        "compile": _bool,
        "precision": _choice("fp32", "bf16"),
        "cudagraphs": _bool,
    },
    "replay": {"size": _positive_int_or_null, "memmap": _bool},
    "eval": {"every_frames": _int(0), "episodes": _int(1)},
    "logger": {
        "backend": _choice("csv", "tensorboard", "wandb", ""),
        "log_every_frames": _int(1),
        "project": lambda v: None if isinstance(v, str) and v else "a non-empty string",
        "exp_name": _str_or_null,
    },
    "checkpoint": {
        "every_frames": _int(0),
        "keep": _int(1),
        "replay_buffer": _bool,
        "resume": _str_or_null,
    },
    "progress_bar": _bool,
}


# algo sub-sections read by one loss only: required with it, rejected with any other.
LOSS_SECTIONS: dict[str, str] = {"cal": "cal", "ppo": "cppo_pid", "pid": "cppo_pid"}


def schema_for(loss: str) -> dict[str, Any]:
    """:data:`SCHEMA` without the ``algo`` sections that ``algo.loss=loss`` does not read."""
    algo = {k: v for k, v in SCHEMA["algo"].items() if LOSS_SECTIONS.get(k, loss) == loss}
    return {**SCHEMA, "algo": algo}


def _check_loss_sections(cfg: Mapping[str, Any]) -> str | None:
    algo = cfg.get("algo")
    if not isinstance(algo, Mapping):
        return None
    loss = algo.get("loss")
    for section, owner in LOSS_SECTIONS.items():
        if section in algo and loss != owner:
            raise ConfigError(
                f"config key 'algo.{section}' is read only by algo.loss={owner}, but "
                f"algo.loss={loss!r}; remove it or choose algo={owner}."
            )
    return loss


def _walk(schema: Mapping[str, Any], cfg: Mapping[str, Any], prefix: str) -> None:
    unknown = sorted(set(cfg) - set(schema))
    if unknown:
        raise ConfigError(
            f"unknown config key(s) {[prefix + k for k in unknown]}; valid keys under "
            f"{prefix.rstrip('.') or 'the root'}: {sorted(schema)}."
        )
    for key, check in schema.items():
        name = prefix + key
        if key not in cfg:
            raise ConfigError(f"missing config key {name!r}.")
        value = cfg[key]
        if isinstance(check, Mapping):
            if not isinstance(value, Mapping):
                raise ConfigError(f"config key {name!r} must be a mapping, got {value!r}.")
            if key == "kwargs":
                continue
            _walk(check, value, name + ".")
            continue
        allowed = check(value)
        if allowed is not None:
            raise ConfigError(f"config key {name!r} must be {allowed}, got {value!r}.")


def _resolve_task_constants(cfg: dict[str, Any]) -> None:
    """Fill ``env.horizon`` and ``env.cost_limit`` from the task registry (their one source).

    ``env.cost_limit`` (D) is only read by the learner and the logs, so any value given
    reaches every place that uses it. The horizon is the env's truncation limit: a value other
    than the one the env will use (the registry's, or ``env.kwargs.horizon`` for tasks that
    take one) would silently cut evaluation short or mis-scale d, so it is rejected.
    """
    env = cfg["env"]
    task = get_task(env["name"])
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
    if env["cost_limit"] is None:
        env["cost_limit"] = float(task.cost_limit)


def _trains_something(cfg: Mapping[str, Any]) -> None:
    """Reject settings under which no gradient update would ever happen."""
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


def _cross_checks(cfg: Mapping[str, Any]) -> None:
    algo, collector, budget = cfg["algo"], cfg["collector"], cfg["algo"]["exploration"]["budget"]
    if collector["frames_per_batch"] % collector["num_envs"]:
        raise ConfigError(
            f"collector.frames_per_batch={collector['frames_per_batch']} must be a multiple of "
            f"collector.num_envs={collector['num_envs']} (each collection step yields one "
            f"transition per env)."
        )
    if collector["workers"] and collector["frames_per_batch"] % collector["workers"]:
        raise ConfigError(
            f"collector.frames_per_batch={collector['frames_per_batch']} must be a multiple of "
            f"collector.workers={collector['workers']}."
        )
    if algo["loss"] in ("sac_lag", "cal"):
        fixed = {
            "num_qvalue_nets": 2,
            "num_quantiles": 1,
            "top_quantiles_to_drop_per_net": 0,
            "bottom_cost_quantiles_to_drop_per_net": 0,
            "cvar_fraction": 1.0,
        }
        if algo["loss"] == "cal":
            fixed["cost_target_action"] = "sample"  # one a' ~ π(s') for both targets
        for key, expected in fixed.items():
            if algo[key] != expected:
                raise ConfigError(
                    f"algo.{key}={algo[key]!r} is fixed to {expected!r} by "
                    f"algo.loss={algo['loss']} (point critics, two for the reward)."
                )
    if algo["loss"] in ("cal", "cppo_pid") and algo["exploration"]["mode"] != "none":
        raise ConfigError(
            f"algo.exploration.mode={algo['exploration']['mode']!r}: algo.loss={algo['loss']} "
            f"acts with its own policy; use algo.exploration.mode=none."
        )
    if algo["loss"] == "cppo_pid":
        if collector["warmup_frames"]:
            raise ConfigError(
                f"collector.warmup_frames={collector['warmup_frames']} must be 0 with "
                f"algo.loss=cppo_pid (on-policy: every rollout comes from the current policy)."
            )
        if cfg["optim"]["batch_size"] > collector["frames_per_batch"]:
            raise ConfigError(
                f"optim.batch_size={cfg['optim']['batch_size']} (the PPO minibatch) exceeds "
                f"collector.frames_per_batch={collector['frames_per_batch']} (the rollout) with "
                f"algo.loss=cppo_pid."
            )
        if collector["workers"]:
            raise ConfigError(
                f"collector.workers={collector['workers']}: algo.loss=cppo_pid collects with "
                f"one Collector; use collector.workers=0 (and collector.num_envs for batching)."
            )
    nets, m = algo["num_qvalue_nets"], algo["num_quantiles"]
    for key in ("top_quantiles_to_drop_per_net", "bottom_cost_quantiles_to_drop_per_net"):
        if algo["loss"] == "tqc_cost" and algo[key] * nets >= nets * m:
            raise ConfigError(
                f"algo.{key}={algo[key]} drops all {nets} x {m} pooled atoms "
                f"(algo.num_qvalue_nets x algo.num_quantiles); it must be < {m}."
            )
    cvar_tail_size(m, algo["cvar_fraction"])
    if algo["multiplier"] == "log" and not algo["lambda_init"] > 0:
        raise ConfigError(
            f"algo.lambda_init={algo['lambda_init']!r} must be > 0 with algo.multiplier=log."
        )
    if algo["multiplier"] == "linear" and algo["lambda_init"] > algo["lambda_max"]:
        raise ConfigError(
            f"algo.lambda_init={algo['lambda_init']} exceeds algo.lambda_max={algo['lambda_max']}."
        )
    if budget["delta_init"] > budget["delta_max"]:
        raise ConfigError(
            f"algo.exploration.budget.delta_init={budget['delta_init']} exceeds "
            f"algo.exploration.budget.delta_max={budget['delta_max']}."
        )
    if not budget["delta_min"] <= budget["delta_init"]:
        raise ConfigError(
            f"algo.exploration.budget.delta_min={budget['delta_min']} exceeds "
            f"algo.exploration.budget.delta_init={budget['delta_init']}."
        )
    if budget["parametrization"] == "linear" and not budget["delta_min"] > 0:
        raise ConfigError(
            f"algo.exploration.budget.delta_min={budget['delta_min']} must be > 0 with "
            f"algo.exploration.budget.parametrization=linear."
        )
    if cfg["env"]["normalize_observations"] and collector["workers"]:
        raise ConfigError(
            f"env.normalize_observations=true with collector.workers={collector['workers']}: "
            f"the running statistics live in the main process's training env; use "
            f"collector.workers=0 (batched envs via collector.num_envs are fine)."
        )
    exploration = algo["exploration"]
    if exploration["bounds_std"] == "sample" and nets < 2:
        raise ConfigError(
            f"algo.exploration.bounds_std=sample needs algo.num_qvalue_nets >= 2, got {nets}."
        )
    for key in ("reward_ub_fraction", "cost_lb_fraction"):
        if exploration[key] is not None:
            cvar_tail_size(m, exploration[key])
    if (
        algo["log_lambda_min"] is not None
        and algo["multiplier"] == "log"
        and math.log(algo["lambda_init"]) < algo["log_lambda_min"]
    ):
        raise ConfigError(
            f"algo.lambda_init={algo['lambda_init']} is below exp(algo.log_lambda_min="
            f"{algo['log_lambda_min']})."
        )
    if budget["enabled"] and algo["exploration"]["mode"] == "none":
        raise ConfigError(
            "algo.exploration.budget.enabled=true has no effect with "
            "algo.exploration.mode=none; disable the budget or choose an exploration mode."
        )
    backend = cfg["logger"]["backend"]
    package = {"tensorboard": "tensorboard", "wandb": "wandb"}.get(backend)
    if package is not None:
        import importlib.util

        if importlib.util.find_spec(package) is None:
            raise ConfigError(
                f"logger.backend={backend!r} needs the {package!r} package: "
                f"pip install 'coxq-torchrl[{package}]', or use logger.backend=csv."
            )
    if cfg["device"].startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            raise ConfigError(f"device={cfg['device']!r} asked for but CUDA is not available.")


def validate_config(cfg: DictConfig | Mapping[str, Any], whole: bool = True) -> dict[str, Any]:
    """Check a composed config and return it as a plain (resolved) dict.

    ``env.horizon`` and ``env.cost_limit`` left null are filled in from the task registry.
    ``whole=False`` checks each key alone and skips the checks between keys (used for the
    command line of a resumed run, whose saved config supplies the rest).

    Raises:
        ConfigError: the first problem found, naming the key and the value.
    """
    if isinstance(cfg, DictConfig):
        plain = OmegaConf.to_container(cfg, resolve=True)
    else:
        plain = copy.deepcopy(dict(cfg))
    loss = _check_loss_sections(plain)
    _walk(schema_for(loss) if isinstance(loss, str) else SCHEMA, plain, "")
    _resolve_task_constants(plain)
    if whole:
        _trains_something(plain)
        _cross_checks(plain)
    return plain
