"""Every access to a private attribute of TorchRL or gymnasium, in one place.

TorchRL 0.15 and gymnasium 1.x have no public accessor for a few things this library needs:
the state a single-process collector carries between batches (for an exact resume), the
copies inside a ``SerialEnv`` and the env inside a wrapper (to save and restore simulator
state), a replay buffer's inner storage (to detach it from temporary files), and gymnasium's
``TimeLimit``/``OrderEnforcing`` counters. Each helper below names the attribute it reads and the
versions it was checked against; when a dependency is upgraded, this file (and
``tests/test_compat.py``) is what to re-check.
"""

from __future__ import annotations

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
