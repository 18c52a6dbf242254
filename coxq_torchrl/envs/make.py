"""``make_env``: any registered safe task as a TorchRL env with the project's conventions."""

from __future__ import annotations

from functools import partial
from typing import Any

import torch
from torchrl.envs import (
    Compose,
    DoubleToFloat,
    EnvBase,
    InitTracker,
    ParallelEnv,
    SerialEnv,
    StepCounter,
    TransformedEnv,
)

from coxq_torchrl.envs.registry import get_task
from coxq_torchrl.transforms import CostSignal, EpisodeSum

__all__ = ["make_env", "safe_env_transforms", "check_task_kwargs"]


def safe_env_transforms() -> Compose:
    """The transforms every safe env gets (docs/ALGORITHM.md, "Data contract"), in order.

    ``CostSignal`` (``"cost"`` → float32, reward-shaped; missing cost is a ``KeyError``),
    ``DoubleToFloat`` (float32 observations), ``StepCounter`` (``"step_count"``) with
    ``InitTracker`` (``"is_init"``, true at an episode's first step) and ``EpisodeSum``
    (``"episode_reward"``, ``"episode_cost"``).

    ``InitTracker`` is there because TorchRL's collectors expect it of every policy that is a
    module (``Collector(env, policy)`` warns in torchrl 0.15 that the env lacks it, and appends it
    from 0.16): with it, a plain collector finds nothing missing in either version. It shares an
    entry with ``StepCounter`` (neither has state) so that the stateful transforms appended
    later (observation normalisation, ``CostRecentBudget``) keep their ``state_dict`` keys.
    """
    return Compose(CostSignal(), DoubleToFloat(), Compose(StepCounter(), InitTracker()),
                   EpisodeSum())


def _build(task, device, task_kwargs: dict[str, Any], **extra: Any) -> EnvBase:
    try:
        return task.build(device=device, **task_kwargs, **extra)
    except TypeError as err:
        # Gymnasium/dm-control constructors reject unknown keywords with a TypeError that does
        # not say which task was asked for.
        raise ValueError(
            f"make_env({task.name!r}): invalid task keyword arguments "
            f"{sorted(task_kwargs)}: {err}"
        ) from err


def make_env(
    name: str,
    *,
    seed: int | None = None,
    device: str | torch.device = "cpu",
    num_envs: int = 1,
    parallel: bool = False,
    **task_kwargs: Any,
) -> TransformedEnv:
    """Build a safe task as a TorchRL env.

    Every env this returns has the same contract whatever its source: float32 observations, a
    per-step ``("next", "cost")`` float32 entry shaped like ``("next", "reward")``,
    ``"episode_reward"``/``"episode_cost"`` running sums and ``"step_count"``.

    Args:
        name: a registered task; see :func:`available_envs`.
        seed: seeds the env with ``env.set_seed(seed)``. The copies of a batched env get
            distinct seeds derived from it by TorchRL (copy 0 gets ``seed`` itself); a natively
            batched task draws every member from one generator seeded with ``seed``. ``None``
            leaves the env unseeded.
        device: device of the env's tensors.
        num_envs: ``> 1`` gives a batch of envs with batch size ``[num_envs]``: natively batched
            tasks (the toy CMDP) grow their own batch; the others become a TorchRL
            ``SerialEnv`` (or ``ParallelEnv`` with ``parallel=True``) of copies.
        parallel: run copies in worker processes (``ParallelEnv``) instead of in this one.
        **task_kwargs: forwarded to the task's constructor (e.g. gymnasium's
            ``render_mode``, or the toy CMDP's options).

    Raises:
        ValueError: unknown ``name`` (the message lists the valid names), ``num_envs < 1``,
            or keyword arguments the task does not accept.

    Examples:
        >>> env = make_env("ToyHazard-v0", num_envs=4, seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "cost"].shape == td["next", "reward"].shape
        True
    """
    task = get_task(name)
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}.")
    device = torch.device(device)
    if task.native_batch:
        batch = [num_envs] if num_envs > 1 else []
        base = _build(task, device, task_kwargs, batch_size=batch)
    elif num_envs == 1:
        base = _build(task, device, task_kwargs)
    else:
        # Build one copy here first so bad kwargs fail fast, before any worker starts.
        _build(task, device, task_kwargs).close()
        batched = ParallelEnv if parallel else SerialEnv
        base = batched(num_envs, partial(_build, task, device, task_kwargs), device=device)
    env = TransformedEnv(base, safe_env_transforms())
    if seed is not None:
        env.set_seed(seed)
    return env


def check_task_kwargs(name: str, task_kwargs: dict[str, Any]) -> None:
    """Check a task's keyword arguments before anything is built for a run.

    Two checks, each where the task's registration allows it (``TaskInfo.accepted_kwargs``,
    ``TaskInfo.cheap_build``): every name must be one the constructor's signature lists, and,
    for a task that builds in milliseconds, one un-batched copy is built on the CPU with them
    and closed, so the constructor's own checks (a range, a type) run here rather than when
    the run builds its envs. Tasks whose construction is expensive (a simulator process) are
    checked by name only.

    Raises:
        ValueError: an unknown name (the accepted ones listed) or the constructor's refusal.

    Examples:
        >>> check_task_kwargs("ToyHazard-v0", {"hazard_radius": 0.3})
        >>> check_task_kwargs("ToyHazard-v0", {"radius": 0.3})  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: ToyHazard-v0 has no task keyword argument 'radius'; it accepts ['hazard_...
    """
    task = get_task(name)
    accepted = task.accepted_kwargs() if task.accepted_kwargs is not None else None
    if accepted is not None:
        unknown = sorted(set(task_kwargs) - set(accepted))
        if unknown:
            shown = ", ".join(repr(k) for k in unknown)
            plural = "s" if len(unknown) > 1 else ""
            raise ValueError(
                f"{name} has no task keyword argument{plural} {shown}; it accepts "
                f"{sorted(accepted) if accepted else 'none'}."
            )
    if task_kwargs and task.cheap_build:
        _build(task, torch.device("cpu"), task_kwargs).close()
