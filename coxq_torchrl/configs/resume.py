"""The config of a resumed run: the run's own saved config, plus only the safe overrides.

``python train_coxq.py checkpoint.resume=<run dir>`` continues that run as it was configured;
the command line may change only keys that cannot break the run's continuity (how long it
runs, how often it logs, evaluates and checkpoints, threads, device and how the update is
executed: compiled, bf16 or as a CUDA graph). Any other key given
with a value other than the saved one is an error that lists every differing key.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from coxq_torchrl.configs.validation import ConfigError

__all__ = [
    "SAFE_ON_RESUME", "resume_config", "differing_keys", "dotted_get", "is_safe_on_resume",
    "override_key",
]

# Keys (or key prefixes) a resumed run may change.
SAFE_ON_RESUME = (
    "frames",
    "threads",
    "device",
    "optim.compile",  # how the same update is executed, not what it computes
    "optim.precision",
    "optim.cudagraphs",
    "collector.compile_policy",  # how the same exploration is executed
    "progress_bar",
    "logger.log_every_frames",
    "logger.project",
    "eval.every_frames",
    "eval.episodes",
    "checkpoint",
)


def _is_safe(key: str) -> bool:
    return any(key == s or key.startswith(s + ".") for s in SAFE_ON_RESUME)


def is_safe_on_resume(key: str) -> bool:
    """Whether a resumed run may change the dotted ``key`` (:data:`SAFE_ON_RESUME`)."""
    return _is_safe(key)


def override_key(override: str) -> str:
    """The dotted key of a command-line override (``+a.b=1`` -> ``a.b``)."""
    return _override_key(override)


def dotted_get(tree: Mapping[str, Any], key: str) -> Any:
    """``tree["a"]["b"]`` for the dotted key ``"a.b"``."""
    for part in key.split("."):
        tree = tree[part]
    return tree


def _set(tree: dict[str, Any], key: str, value: Any) -> None:
    *parents, last = key.split(".")
    for part in parents:
        tree = tree[part]
    tree[last] = copy.deepcopy(value)


def differing_keys(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two nested configs (``env.kwargs`` whole).

    Examples:
        >>> differing_keys({"seed": 0, "env": {"name": "A", "gamma": 0.9}},
        ...                {"seed": 0, "env": {"name": "B", "gamma": 0.9}})
        ['env.name']
    """
    if isinstance(a, Mapping) and isinstance(b, Mapping) and not prefix.endswith("kwargs."):
        out = []
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(prefix + key)
            else:
                out += differing_keys(a[key], b[key], prefix + key + ".")
        return out
    return [] if a == b else [prefix.rstrip(".")]


def _override_key(override: str) -> str:
    return override.lstrip("+~").split("=", 1)[0]


def resume_config(
    saved: dict[str, Any], requested: dict[str, Any], overrides: list[str] | None
) -> dict[str, Any]:
    """The config to resume with: ``saved`` plus the safe values of ``requested``.

    Args:
        saved: the validated config stored in the checkpoint.
        requested: the validated config of this call.
        overrides: the command line's overrides (``key=value``, hydra's
            ``overrides.task``); only these keys are taken from ``requested``. ``None``
            (a config built in code): every key of ``requested`` counts as given.

    Raises:
        ConfigError: a key that is not safe to change has another value than the saved one
            (every such key is listed with both values).
    """
    if overrides is None:
        keys = differing_keys(saved, requested)
    else:
        keys = []
        for override in overrides:
            key = _override_key(override)
            if key.split(".")[0] not in saved:
                raise ConfigError(
                    f"checkpoint.resume: the override {override!r} cannot be applied to a "
                    f"resumed run (it continues with its saved config); drop it."
                )
            keys += [key] if _is_safe(key) else [
                d for d in differing_keys(dotted_get(saved, key), dotted_get(requested, key),
                                          key + ".")
            ]
    unsafe = [k for k in keys if not _is_safe(k)]
    if unsafe:
        shown = "; ".join(
            f"{k}: checkpoint {_show(saved, k)}, requested {_show(requested, k)}" for k in unsafe
        )
        raise ConfigError(
            f"checkpoint.resume: the run was trained with another config; differing keys: "
            f"{shown}. A resumed run keeps its saved config; only {list(SAFE_ON_RESUME)} "
            f"may change."
        )
    out = copy.deepcopy(saved)
    for key in keys:
        _set(out, key, dotted_get(requested, key))
    _set(out, "checkpoint.resume", requested["checkpoint"]["resume"])
    return out


def _show(tree: Mapping[str, Any], key: str) -> str:
    try:
        return repr(dotted_get(tree, key))
    except (KeyError, TypeError):
        return "(absent)"
