"""The table of safe tasks: name → how to build it, and the constants of its benchmark."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial

from torchrl.envs import EnvBase

__all__ = ["TaskInfo", "register_task", "register_family", "get_task", "available_envs"]


@dataclass(frozen=True)
class TaskInfo:
    """One safe task as :func:`~coxq_torchrl.envs.make_env` knows it.

    Attributes:
        name: the id passed to ``make_env`` (e.g. ``"SafetyHopperVelocity-v1"``).
        family: benchmark family (``"velocity"``, ``"dmc_velocity"``, ``"toy"``, ...).
        build: ``build(device=..., **task_kwargs)`` returning one un-transformed TorchRL env
            that emits the cost as a ``"cost"`` observation (or an info entry already read
            into one). Natively batched tasks also accept ``batch_size``.
        cost_limit: the family's episodic cost limit D.
        horizon: episode length T in steps (the truncation limit).
        native_batch: the env is batched in torch itself, so ``num_envs`` becomes its batch
            size instead of a ``SerialEnv``/``ParallelEnv`` of copies.
    """

    name: str
    family: str
    build: Callable[..., EnvBase]
    cost_limit: float
    horizon: int
    native_batch: bool = False


_TASKS: dict[str, TaskInfo] = {}


def register_task(info: TaskInfo) -> TaskInfo:
    """Add a task to the table; a second registration of the same name is an error."""
    if info.name in _TASKS:
        raise ValueError(f"task {info.name!r} is already registered ({_TASKS[info.name].family}).")
    _TASKS[info.name] = info
    return info


def register_family(
    family: str,
    names: Iterable[str],
    build: Callable[..., EnvBase],
    *,
    cost_limit: float,
    horizon: int,
) -> None:
    """Register every task of one family; ``build(name, device=..., **task_kwargs)`` builds one."""
    for name in names:
        register_task(
            TaskInfo(
                name=name,
                family=family,
                build=partial(build, name),
                cost_limit=cost_limit,
                horizon=horizon,
            )
        )


def available_envs(family: str | None = None) -> list[str]:
    """Sorted task names, optionally of one family."""
    return sorted(n for n, t in _TASKS.items() if family is None or t.family == family)


def get_task(name: str) -> TaskInfo:
    """The task called ``name``; an unknown name raises ``ValueError`` listing the valid ones."""
    try:
        return _TASKS[name]
    except KeyError:
        raise ValueError(
            f"unknown env name {name!r}. Valid names: {', '.join(available_envs())}."
        ) from None
