"""Every access to a private attribute or function of TorchRL or gymnasium (and of hydra,
OmegaConf and tqdm), in one place.

TorchRL 0.15 and gymnasium 1.x have no public accessor for a few things this library needs:
the state a single-process collector carries between batches (for an exact resume), the
copies inside a ``SerialEnv`` and the env inside a wrapper (to save and restore simulator
state), a replay buffer's inner storage (to detach it from temporary files), a sampler's
random generator, the source and target parameters a target-network updater pairs (for one
fused update), a loss module's ``_apply`` (to move a loss held outside a module's children),
gymnasium's ``TimeLimit``/``OrderEnforcing`` counters, and the ``vmap`` wrapper TorchRL's
losses evaluate their critic ensembles with (for the cost ensemble, evaluated as the reward
one). Hydra, OmegaConf and tqdm lend three more: the basic sweeper's expansion of a sweep, a
config node object, and tqdm's clock. Each helper below names what it reads and the versions
it was checked against; when a dependency is upgraded, this file (and ``tests/test_compat.py``)
is what to re-check.

Subclasses use their TorchRL base class's protected members as TorchRL's own subclasses do
(``TQCCostLoss`` is a ``TQCLoss``, ``SafeDMControlWrapper`` a ``DMControlWrapper``): those are
listed in :data:`LOSS_BASE_MEMBERS` and :data:`WRAPPER_BASE_MEMBERS`, which the tests check
against the installed classes. The hooks TorchRL documents for subclasses (a ``Transform``'s
``_call``/``_reset``, an ``EnvBase``'s ``_step``/``_reset``/``_set_seed``) are not listed.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

# The versions every helper below was read against (their sources, not only their behaviour).
CHECKED_AGAINST = {
    "torchrl": "0.15.0",
    "tensordict": "0.15.7",
    "gymnasium": "1.4.0",
    "hydra-core": "1.3.8",
    "omegaconf": "2.3.1",
    "tqdm": "4.70.2",
}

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


def wrapped_env_if_any(env: Any) -> Any:
    """:func:`wrapped_env`, or ``None`` for an env that wraps no library env (one written on
    ``EnvBase``)."""
    return getattr(env, "_env", None)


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


def sampler_generator(sampler: Any) -> Any:
    """The ``torch.Generator`` a replay buffer gave its sampler (``Sampler._rng``, set by
    ``ReplayBuffer.set_rng`` from ``ReplayBuffer(generator=...)``, TorchRL 0.15.0), or ``None``
    (torch's global generator then draws)."""
    return getattr(sampler, "_rng", None)


def target_updater_pairs(updater: Any) -> list[tuple[Any, Any]]:
    """``(source, target)`` parameter tensordicts of a TorchRL target-network updater
    (``SoftUpdate``/``HardUpdate``), paired as ``TargetNetUpdater.step`` pairs them
    (``_target_names``, ``_sources``, ``_targets``, TorchRL 0.15.0).

    Like ``step``, it first reads each target name on the loss module, which refreshes the
    loss's view of its target parameters.
    """
    for name in updater._target_names:
        getattr(updater.loss_module, name)
    return [
        (param, updater._targets.get(f"target_{key}")) for key, param in updater._sources.items()
    ]


def apply_to_module(module: Any, fn: Callable) -> Any:
    """``module._apply(fn)``: convert a module's parameters and buffers (what ``.to()``,
    ``.double()`` call), for a module held outside another's children. ``torch.nn.Module._apply``
    is protected, and TorchRL's ``LossModule._apply`` overrides it taking ``fn`` alone (no
    ``recurse``, TorchRL 0.15.0)."""
    return module._apply(fn)


def tqdm_time(bar: Any) -> float:
    """A tqdm bar's clock (``tqdm._time``, tqdm 4.70: ``time.time`` unless a test swaps it),
    what the bar's own ``start_t`` and ``last_print_t`` are read from."""
    return bar._time()


def omegaconf_node(config: Any, key: str) -> Any:
    """The node object of ``config[key]`` even when its value is ``MISSING``
    (``DictConfig._get_node``, OmegaConf 2.3.1), to set a flag such as ``struct`` on it."""
    return config._get_node(key)


def basic_sweeper_jobs(parsed_overrides: list) -> list[list[str]]:
    """Each job's overrides of a sweep, in the order hydra's basic sweeper launches them
    (``hydra._internal.core_plugins.basic_sweeper.BasicSweeper.split_arguments``, hydra-core
    1.3.8, with no ``max_batch_size``)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper

    return [list(job) for chunk in BasicSweeper.split_arguments(parsed_overrides, None)
            for job in chunk]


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


# The protected members of torchrl.envs.DMControlWrapper that SafeDMControlWrapper overrides and
# calls through super() (TorchRL 0.15.0): the spec builder and the step and reset output
# conversions.
WRAPPER_BASE_MEMBERS = ("_make_specs", "_output_transform", "_reset_output_transform")


def vmap_func(module: Any, in_dims: tuple, *, randomness: str, pseudo_vmap: bool) -> Callable:
    """``module`` called as ``f(tensordict, params)`` over stacked ``params``, vmapped as
    TorchRL's losses call their critic ensembles (``torchrl.objectives.utils._vmap_func``,
    TorchRL 0.15.0); ``pseudo_vmap=True`` loops over the parameters instead."""
    from torchrl.objectives.utils import _vmap_func

    return _vmap_func(module, in_dims, randomness=randomness, pseudo_vmap=pseudo_vmap)
