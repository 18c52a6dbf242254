"""Every access to a private attribute or function of TorchRL or gymnasium, in one place.

TorchRL 0.15 and gymnasium 1.x have no public accessor for a few things this library needs:
the state a single-process collector carries between batches (for an exact resume), the
copies inside a ``SerialEnv`` and the env inside a wrapper (to save and restore simulator
state), a replay buffer's inner storage (to detach it from temporary files), gymnasium's
``TimeLimit``/``OrderEnforcing`` counters, and the ``vmap`` wrapper TorchRL's losses evaluate
their critic ensembles with (for the cost ensemble, evaluated as the reward one). Each helper
below names what it reads and the versions it was checked against; when a dependency is
upgraded, this file (and ``tests/test_compat.py``) is what to re-check.

Subclasses use their TorchRL base class's protected members as TorchRL's own subclasses do
(``TQCCostLoss`` is a ``TQCLoss``): those are listed in :data:`LOSS_BASE_MEMBERS`, which the
tests check against the installed ``TQCLoss``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

# The versions every helper below was read against (their sources, not only their behaviour).
CHECKED_AGAINST = {"torchrl": "0.15.0", "tensordict": "0.15.7", "gymnasium": "1.4.0"}

# gymnasium 1.4.0: TimeLimit._elapsed_steps (wrappers/common.py) counts the episode's steps,
# OrderEnforcing._has_reset whether reset was called; neither has a setter.
GYM_COUNTERS = ("_elapsed_steps", "_has_reset")


def collector_carrier(collector: Any) -> Any:
    """The tensordict a single-process ``torchrl.collectors.Collector`` carries to its next step
    (``Collector._carrier``, TorchRL 0.15.0), or ``None`` when it has none."""
    return getattr(collector, "_carrier", None)


def set_collector_carrier(collector: Any, carrier: Any) -> None:
    """Replace the step a ``Collector`` carries (``Collector._carrier``, TorchRL 0.15.0)."""
    collector._carrier = carrier


def serial_env_copies(env: Any) -> list:
    """The env copies of a started ``SerialEnv`` (``SerialEnv._envs``, TorchRL 0.15.0)."""
    return env._envs


def wrapped_env(env: Any) -> Any:
    """The library env inside a TorchRL wrapper (``GymWrapper._env``, ``DMControlWrapper._env``;
    ``_EnvWrapper._env``, TorchRL 0.15.0)."""
    return env._env


def gym_counters(layer: Any) -> dict[str, Any]:
    """The :data:`GYM_COUNTERS` one gymnasium wrapper layer has (gymnasium 1.4.0)."""
    return {k: getattr(layer, k) for k in GYM_COUNTERS if hasattr(layer, k)}


def set_gym_counters(layer: Any, values: dict[str, Any]) -> None:
    """Put back what :func:`gym_counters` read (gymnasium 1.4.0)."""
    for key, value in values.items():
        if key not in GYM_COUNTERS:
            raise ValueError(f"not a gymnasium counter: {key!r}; expected one of {GYM_COUNTERS}.")
        setattr(layer, key, value)


def replay_inner_storage(replay: Any) -> Any:
    """The storage a replay buffer's storage wraps (``ReplayBuffer.storage._storage``: the
    tensordict of a ``LazyTensorStorage``/``LazyMemmapStorage``, TorchRL 0.15.0)."""
    return storage_tensordict(replay.storage)


def storage_tensordict(storage: Any) -> Any:
    """The tensordict a ``LazyTensorStorage``/``LazyMemmapStorage`` writes into
    (``Storage._storage``, TorchRL 0.15.0)."""
    return storage._storage


def set_replay_inner_storage(replay: Any, storage: Any) -> None:
    """Replace what :func:`replay_inner_storage` returns (TorchRL 0.15.0)."""
    replay.storage._storage = storage


# The protected members of torchrl.objectives.TQCLoss (and its bases SACLoss, LossModule) that
# TQCCostLoss uses or overrides (TorchRL 0.15.0): the tensordict-key dataclass, the in/out key
# caches, the vmapped critic calls and their builder, the temperature, the loss cache dropped
# for pickling, the weighted reduction and the priority-weight lookup.
LOSS_BASE_MEMBERS = (
    "_AcceptedKeys",
    "_set_in_keys",
    "_in_keys",
    "_out_keys",
    "_make_vmap",
    "_vmap_qnetworkN0",
    "_alpha",
    "_cache",
    "_reduce_loss",
    "_maybe_get_priority_weight",
)


def vmap_func(module: Any, in_dims: tuple, *, randomness: str, pseudo_vmap: bool) -> Callable:
    """``module`` called as ``f(tensordict, params)`` over stacked ``params``, vmapped as
    TorchRL's losses call their critic ensembles (``torchrl.objectives.utils._vmap_func``,
    TorchRL 0.15.0); ``pseudo_vmap=True`` loops over the parameters instead."""
    from torchrl.objectives.utils import _vmap_func

    return _vmap_func(module, in_dims, randomness=randomness, pseudo_vmap=pseudo_vmap)
