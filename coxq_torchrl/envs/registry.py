"""The table of safe tasks: name → how to build it, and the constants of its benchmark.

A task's constants (its episodic cost limit D, horizon T and discount γ, and the Q-scale
limit d derived from them) have this one source: the training configs leave them null and
take them from here, and an agent built by hand reads them from :func:`get_task`.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import partial

from torchrl.envs import EnvBase

from coxq_torchrl.limits import episodic_to_q_limit, rejects_cost_limit

__all__ = [
    "TaskInfo",
    "register_task",
    "register_family",
    "get_task",
    "available_envs",
    "keyword_names",
    "gym_keyword_names",
    "MAKE_ENV_ARGUMENTS",
]

# What make_env sets itself (from the run's seed, device and collector.num_envs): never a task
# keyword, even where the constructor has a parameter of that name.
MAKE_ENV_ARGUMENTS = ("name", "seed", "device", "num_envs", "parallel", "batch_size")


@rejects_cost_limit("episode_cost_limit")
@dataclass(frozen=True)
class TaskInfo:
    """One safe task as :func:`~coxq_torchrl.envs.make_env` knows it.

    Attributes:
        name: the id passed to ``make_env`` (e.g. ``"SafetyHopperVelocity-v1"``).
        family: benchmark family (``"velocity"``, ``"dmc_velocity"``, ``"toy"``, ...).
        build: ``build(device=..., **task_kwargs)`` returning one un-transformed TorchRL env
            that emits the cost as a ``"cost"`` observation (or an info entry already read
            into one). Natively batched tasks also accept ``batch_size``.
        episode_cost_limit: the family's episodic cost limit D, on an episode's undiscounted
            cost sum.
        horizon: episode length T in steps (the truncation limit).
        gamma: the family's discount γ, in ``[0, 1)``.
        native_batch: the env is batched in torch itself, so ``num_envs`` becomes its batch
            size instead of a ``SerialEnv``/``ParallelEnv`` of copies.
        accepted_kwargs: ``accepted_kwargs()`` returns the names of the task keyword
            arguments ``build`` forwards, read from the constructor's signature
            (:func:`keyword_names`) when asked, or ``None`` where the constructor takes
            ``**kwargs`` and the names cannot be listed. ``None``: not known.
        cheap_build: one un-batched copy builds on the CPU in milliseconds (no simulator
            process to start), so :func:`~coxq_torchrl.envs.check_task_kwargs` may build one
            to run the constructor's own checks on the task keyword arguments.

    :attr:`q_cost_limit` is d, the limit on the Q scale that D, T and γ give.

    Examples:
        >>> from coxq_torchrl.envs import get_task
        >>> task = get_task("SafetyHopperVelocity-v1")
        >>> task.episode_cost_limit, task.horizon, task.gamma, round(task.q_cost_limit, 6)
        (25.0, 1000, 0.99, 2.5)
    """

    name: str
    family: str
    build: Callable[..., EnvBase]
    episode_cost_limit: float
    horizon: int
    gamma: float
    native_batch: bool = False
    accepted_kwargs: Callable[[], tuple[str, ...] | None] | None = None
    cheap_build: bool = False

    def __post_init__(self) -> None:
        # Checked here, so that a bad constant fails at registration, not in a training run.
        try:
            self.q_cost_limit  # noqa: B018
        except ValueError as err:
            raise ValueError(f"task {self.name!r}: {err}") from None

    @property
    def q_cost_limit(self) -> float:
        """``d = (D / T) / (1 − γ)``, the limit on the Q scale of the losses and the budget.

        A preset may use another d (``algo.q_cost_limit``: the navigation preset's 1.0).
        """
        return episodic_to_q_limit(self.episode_cost_limit, self.horizon, self.gamma)


_TASKS: dict[str, TaskInfo] = {}


def register_task(info: TaskInfo) -> TaskInfo:
    """Add a task to the table; a second registration of the same name is an error."""
    if info.name in _TASKS:
        raise ValueError(f"task {info.name!r} is already registered ({_TASKS[info.name].family}).")
    _TASKS[info.name] = info
    return info


@rejects_cost_limit("episode_cost_limit")
def register_family(
    family: str,
    names: Iterable[str],
    build: Callable[..., EnvBase],
    *,
    episode_cost_limit: float,
    horizon: int,
    gamma: float,
    accepted_kwargs: Callable[[str], tuple[str, ...] | None] | None = None,
    cheap_build: bool = False,
) -> None:
    """Register every task of one family; ``build(name, device=..., **task_kwargs)`` builds one
    and ``accepted_kwargs(name)`` lists its task keyword arguments (see :class:`TaskInfo`)."""
    for name in names:
        register_task(
            TaskInfo(
                name=name,
                family=family,
                build=partial(build, name),
                episode_cost_limit=episode_cost_limit,
                horizon=horizon,
                gamma=gamma,
                accepted_kwargs=None if accepted_kwargs is None else partial(accepted_kwargs, name),
                cheap_build=cheap_build,
            )
        )


def keyword_names(
    fn: Callable[..., object], *, fixed: Iterable[str] = ()
) -> tuple[str, ...] | None:
    """The keyword parameters of ``fn``'s signature, without ``fixed`` (set by the builder or
    the task's registration) and :data:`MAKE_ENV_ARGUMENTS`; ``None`` if ``fn`` takes
    ``**kwargs`` (the names it accepts are then not in its signature).

    Examples:
        >>> def build(scenario, *, rate=1.0, seed=None): ...
        >>> keyword_names(build, fixed=["scenario"])
        ('rate',)
        >>> keyword_names(lambda **kw: None) is None
        True
    """
    skip = set(fixed) | set(MAKE_ENV_ARGUMENTS) | {"self"}
    names = []
    # A class's own __init__: an env class's metaclass __call__ would hide its parameters.
    target = fn.__init__ if inspect.isclass(fn) else fn
    for param in inspect.signature(target).parameters.values():
        if param.kind is param.VAR_KEYWORD:
            return None
        if param.kind in (param.POSITIONAL_OR_KEYWORD, param.KEYWORD_ONLY):
            if param.name not in skip:
                names.append(param.name)
    return tuple(names)


def gym_keyword_names(gym_id: str) -> tuple[str, ...] | None:
    """The task keyword arguments of ``gymnasium.make(gym_id, **kwargs)``: ``gymnasium.make``'s
    own options and its entry point's parameters, without those its registration fixes.

    ``max_episode_steps`` is left out: the episode length is the task registry's ``horizon``
    (``env.horizon``), which the cost limit's scaling and the evaluation rely on.
    """
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    spec = gym.spec(gym_id)
    entry = spec.entry_point
    entry_names = keyword_names(load_env_creator(entry) if isinstance(entry, str) else entry,
                                fixed=spec.kwargs)
    if entry_names is None:
        return None
    # gymnasium.make's named options (its **kwargs are the entry point's).
    own = [
        p.name for p in inspect.signature(gym.make).parameters.values()
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)
        and p.name not in ("id", "max_episode_steps")
    ]
    return tuple(sorted(set(entry_names) | set(own)))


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
