"""The two cost limits of a safe task, the conversion between them, and the refusal of the old
name that meant either.

* ``episode_cost_limit``, ``D``: the limit on an episode's undiscounted cost sum, what an
  evaluation reports against (the task registry's, ``env.episode_cost_limit``,
  ``PIDLagrangian``).
* ``q_cost_limit``, ``d``: the limit on the Q scale, on the expected discounted cost from a
  state and action, what the off-policy losses, the cost budget and the exploration module
  compare the cost critics with (``algo.q_cost_limit``).

A policy that spends ``D`` evenly over ``T`` steps pays ``D / T`` per step, whose discounted
sum is ``d = (D / T) / (1 − γ)``: on the toy task ``D = 2`` and ``d = 0.8``. Both were once
called ``cost_limit``, so a number meant for one silently became the other; a component given
``cost_limit=`` now raises :class:`RenamedKeywordError`, saying which one it takes and how to
convert.

Kept apart from any one layer (envs and transforms may not import the math of
:mod:`coxq_torchrl.functional`, which re-exports :func:`episodic_to_q_limit`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, Literal, TypeVar

__all__ = [
    "EPISODE_COST_LIMIT",
    "Q_COST_LIMIT",
    "OLD_NAME",
    "RenamedKeywordError",
    "episodic_to_q_limit",
    "renamed_cost_limit_message",
    "rejects_cost_limit",
]

EPISODE_COST_LIMIT = "episode_cost_limit"
Q_COST_LIMIT = "q_cost_limit"
OLD_NAME = "cost_limit"

Limit = Literal["episode_cost_limit", "q_cost_limit"]
F = TypeVar("F", bound=Callable[..., Any])


class RenamedKeywordError(TypeError, ValueError):
    """A component was given ``cost_limit=``, the old name of both cost limits.

    A ``TypeError``, as Python's own "unexpected keyword argument" would be, and a
    ``ValueError``, as the library's other refusals of bad input are.
    """


def episodic_to_q_limit(episode_cost_limit: float, horizon: int, gamma: float) -> float:
    """The cost limit on the Q scale: ``d = (D / T) / (1 − γ)``.

    A policy that spends its episodic budget ``D`` evenly over ``T`` steps pays ``D/T`` per
    step, whose discounted sum is ``(D/T)/(1−γ)``.

    Examples:
        >>> round(episodic_to_q_limit(25.0, 1000, 0.99), 6)  # the velocity tasks
        2.5
        >>> round(episodic_to_q_limit(2.0, horizon=50, gamma=0.95), 6)  # the toy task
        0.8
    """
    if isinstance(episode_cost_limit, bool) or not (
        isinstance(episode_cost_limit, (int, float)) and episode_cost_limit >= 0
    ):
        raise ValueError(
            f"episode_cost_limit must be a number >= 0, got {episode_cost_limit!r}."
        )
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}.")
    if isinstance(gamma, bool) or not (isinstance(gamma, (int, float)) and 0 <= gamma < 1):
        raise ValueError(f"gamma must be in [0, 1), got {gamma!r}.")
    return float(episode_cost_limit) / horizon / (1.0 - gamma)


def renamed_cost_limit_message(owner: str, limit: Limit, value: Any) -> str:
    """What :class:`RenamedKeywordError` says: which limit ``owner`` takes and how to convert.

    Examples:
        >>> message = renamed_cost_limit_message("TQCCostLoss", "q_cost_limit", 2.0)
        >>> message.split(", not ")[0]
        'TQCCostLoss takes q_cost_limit (d, the limit on the Q scale)'
        >>> message.split(" use ")[1]
        'q_cost_limit=episodic_to_q_limit(D, horizon=T, gamma=γ) or get_task(name).q_cost_limit.'
    """
    got = f"(got {OLD_NAME}={value!r})"
    if limit == Q_COST_LIMIT:
        return (
            f"{owner} takes q_cost_limit (d, the limit on the Q scale), not {OLD_NAME} {got}; "
            f"for an episodic limit D over horizon T with discount γ use "
            f"q_cost_limit=episodic_to_q_limit(D, horizon=T, gamma=γ) or "
            f"get_task(name).q_cost_limit."
        )
    if limit == EPISODE_COST_LIMIT:
        return (
            f"{owner} takes episode_cost_limit (D, the limit on an episode's undiscounted cost "
            f"sum), not {OLD_NAME} {got}; a limit d on the Q scale over horizon T with "
            f"discount γ is D = d · (1 − γ) · T (get_task(name).episode_cost_limit is a "
            f"task's D)."
        )
    raise ValueError(f"limit must be {EPISODE_COST_LIMIT!r} or {Q_COST_LIMIT!r}, got {limit!r}.")


def rejects_cost_limit(limit: Limit) -> Callable[[F], F]:
    """Decorate a function, method or class (its ``__init__``) taking ``limit`` so that a call
    with the old ``cost_limit=`` raises :class:`RenamedKeywordError` before anything runs.

    The signature is the decorated one's (``inspect.signature`` follows ``__wrapped__``), so
    ``cost_limit`` is in no public signature.

    Examples:
        >>> @rejects_cost_limit("episode_cost_limit")
        ... def make(*, episode_cost_limit: float) -> float:
        ...     return episode_cost_limit
        >>> make(episode_cost_limit=2.0)
        2.0
        >>> make(cost_limit=2.0)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        coxq_torchrl.limits.RenamedKeywordError: make takes episode_cost_limit (D, ...
    """
    renamed_cost_limit_message("", limit, None)  # an unknown limit fails at decoration

    def decorate(target: F) -> F:
        if isinstance(target, type):
            target.__init__ = decorate(target.__init__)
            return target
        name = target.__qualname__

        @functools.wraps(target)
        def checked(*args: Any, **kwargs: Any) -> Any:
            if OLD_NAME in kwargs:
                # An __init__ names the class it builds (a subclass's, if it inherits it).
                owner = type(args[0]).__name__ if target.__name__ == "__init__" else name
                raise RenamedKeywordError(
                    renamed_cost_limit_message(owner, limit, kwargs[OLD_NAME])
                )
            return target(*args, **kwargs)

        return checked  # type: ignore[return-value]

    return decorate
