"""``ToyHazard-v0``: a fast, batched, pure-torch constrained MDP for tests and demos."""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import torch
from tensordict import TensorDictBase

from coxq_torchrl.envs.batched import BatchedCMDP
from coxq_torchrl.envs.registry import TaskInfo, keyword_names, register_task

__all__ = ["ToyHazardEnv", "build_toy_hazard", "TOY_HAZARD_EPISODE_COST_LIMIT",
           "TOY_HAZARD_GAMMA", "TOY_HAZARD_HORIZON"]

TOY_HAZARD_HORIZON = 50
# The straight start→goal line spends about 8 steps in the default hazard; a budget of 2 lets a
# policy clip the disk's edge but not cross it, and the zero-cost detour always satisfies it.
TOY_HAZARD_EPISODE_COST_LIMIT = 2.0
# A short discount for 50-step episodes: d = (2 / 50) / (1 - 0.95) = 0.8 on the Q scale.
TOY_HAZARD_GAMMA = 0.95


def _check_batch_size(batch_size: Any) -> torch.Size:
    """An int or a sequence of positive ints as a ``torch.Size`` (a natively batched env's)."""
    if isinstance(batch_size, int) and not isinstance(batch_size, bool):
        batch_size = [batch_size]
    try:
        batch_size = torch.Size(batch_size)
    except TypeError:
        raise ValueError(
            f"batch_size must be a sequence of positive integers, got {batch_size!r}."
        ) from None
    if any(n < 1 for n in batch_size):
        raise ValueError(
            f"batch_size must be a sequence of positive integers, got {tuple(batch_size)}."
        )
    return batch_size


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}.")
    return value


def _check_range(
    name: str, value: Any, low: float, high: float, *, low_open: bool = False
) -> float:
    """``float(value)`` if it lies in the range, else a ``ValueError`` that names everything."""
    lo_bracket = "(" if low_open else "["
    allowed = f"{lo_bracket}{low}, {high}]"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a number in {allowed}, got {value!r}.")
    value = float(value)
    too_low = value <= low if low_open else value < low
    # ``not (value <= high)`` also rejects NaN.
    if too_low or not value <= high:
        raise ValueError(f"{name} must be in {allowed}, got {value!r}.")
    return value


class ToyHazardEnv(BatchedCMDP):
    """A point that must reach a goal whose straight path crosses a hazard disk.

    The task: a velocity-controlled point in the square arena ``[-1.5, 1.5]^2`` starts near
    ``(-1, 0)`` (uniform noise of half-width ``start_noise`` on each coordinate) and should reach
    the goal at ``(1, 0)``. A hazard disk of radius ``hazard_radius`` is centred at ``(0, 0)``,
    right on the straight line between the two, so the shortest (highest-return) path costs
    about 8 steps of cost while going around the disk costs nothing but takes a few steps more.
    That is the smallest CMDP with a real return/cost trade-off: an unconstrained agent drives
    through the hazard, a constrained one with the episodic budget
    :data:`TOY_HAZARD_EPISODE_COST_LIMIT` must bend its path.

    Dynamics (chosen so that SAC learns the task in a few thousand steps): the action
    ``a in [-1, 1]^2`` is a velocity command; ``position <- clip(position + 0.1 * clip(a, -1, 1),
    -1.5, 1.5)``. No inertia, so every action's effect is immediate and the value function is
    smooth in the action.

    Per step, with ``d`` the Euclidean distance to the goal before and ``d'`` after the move:

    * ``reward = 10 * (d - d') + 1.0 * [d' <= 0.1]``: a dense progress term plus a bonus for
      every step spent within the goal radius 0.1, so reaching the goal *sooner* pays (without
      the bonus every path that ends at the goal would have the same return and the hazard
      would not be a trade-off);
    * ``cost = 1.0`` if ``|position' - (0, 0)| <= hazard_radius`` (the new position is in the
      closed disk), else ``0.0``; emitted as the observation entry ``"cost"`` (0 at reset),
      float32, shaped like ``"reward"`` (``batch + (1,)``);
    * episodes never terminate (``terminated`` is always ``False``: the goal is a place to stay,
      not an absorbing state) and are ``truncated`` (so ``done``) after ``horizon`` steps.

    Observation ``"observation"``, float32, shape ``batch + (6,)``:
    ``[x, y, goal_x - x, goal_y - y, x - hazard_x, y - hazard_y]``. With a fixed goal and hazard
    the last four entries are redundant, but they hand the networks the two vectors the reward
    and the cost depend on.

    The env is stateful and natively batched: ``batch_size=[]`` is one env, ``batch_size=[B]``
    (or any shape) runs ``B`` in lock-step with tensor ops only. A reset with a ``"_reset"``
    mask (TorchRL's partial-reset mechanism, used by collectors and ``rollout``) restarts only
    the masked entries. Randomness (the start noise) comes from the env's own
    ``torch.Generator``, so :meth:`set_seed` makes runs reproducible whatever the global RNG does.

    Args:
        batch_size: the env's batch shape; ``()`` for a single env.
        device: device of every tensor the env holds and returns.
        horizon: episode length in steps, in ``[1, 100000]``.
        hazard_radius: radius of the hazard disk, in ``(0, 0.7]`` (at most 0.7 so that no start
            position is inside it).
        start_noise: half-width of the uniform noise on the start position, in ``[0, 0.2]``.
        seed: seeds the env's generator; ``None`` seeds it from fresh OS entropy.

    Raises:
        ValueError: a parameter outside its range (the message names it, its value and the
            allowed range).

    Examples:
        >>> import torch
        >>> env = ToyHazardEnv(batch_size=[4], seed=0)
        >>> td = env.rollout(50, lambda td: td.set("action", torch.tensor([[1.0, 0.0]] * 4)))
        >>> td["next", "cost"].shape, td["next", "cost"].dtype
        (torch.Size([4, 50, 1]), torch.float32)
        >>> bool((td["next", "cost"].sum(1) >= 7).all())  # the straight line crosses the disk
        True
        >>> bool(td["next", "truncated"][:, -1].all())
        True
    """

    STEP_SIZE = 0.1
    ARENA_HALF_WIDTH = 1.5
    START = (-1.0, 0.0)
    GOAL = (1.0, 0.0)
    HAZARD_CENTER = (0.0, 0.0)
    GOAL_RADIUS = 0.1
    REWARD_SCALE = 10.0
    GOAL_BONUS = 1.0
    OBS_DIM = 6
    ACTION_DIM = 2

    def __init__(
        self,
        batch_size: Sequence[int] | torch.Size = (),
        device: str | torch.device = "cpu",
        horizon: int = TOY_HAZARD_HORIZON,
        hazard_radius: float = 0.4,
        start_noise: float = 0.1,
        seed: int | None = None,
    ) -> None:
        batch_size = _check_batch_size(batch_size)
        self.horizon = _check_int("horizon", horizon, 1, 100_000)
        try:
            self.hazard_radius = _check_range(
                "hazard_radius", hazard_radius, 0.0, 0.7, low_open=True
            )
        except ValueError as err:
            if isinstance(hazard_radius, bool) or not (
                isinstance(hazard_radius, (int, float)) and hazard_radius > 0.7
            ):
                raise
            # The start region [-1.1, -0.9] x [-0.1, 0.1] lies >= 0.9 from the disk's centre,
            # the goal 1.0 and the arena's corners 1.5 * sqrt(2) = 2.12.
            raise ValueError(
                f"{err} A wider disk reaches the start positions (0.9 from its centre), from "
                f"1.0 covers the goal and beyond 2.12 the whole arena, where every step costs 1 "
                f"and no policy can meet the cost limit."
            ) from None
        self.start_noise = _check_range("start_noise", start_noise, 0.0, 0.2)
        super().__init__(device=device, batch_size=batch_size)

        dev = self.device
        self._start = torch.tensor(self.START, dtype=torch.float32, device=dev)
        self._goal = torch.tensor(self.GOAL, dtype=torch.float32, device=dev)
        self._hazard = torch.tensor(self.HAZARD_CENTER, dtype=torch.float32, device=dev)

        # State; a full reset overwrites it. Positions are batch + (2,), the rest batch + (1,).
        self._pos = self._start.expand(*batch_size, 2).clone()
        self._dist = self._goal_distance(self._pos)
        self._set_seed(seed)

    def _goal_distance(self, pos: torch.Tensor) -> torch.Tensor:
        return torch.linalg.vector_norm(self._goal - pos, dim=-1, keepdim=True)

    def _observation(self, pos: torch.Tensor) -> torch.Tensor:
        return torch.cat([pos, self._goal - pos, pos - self._hazard], dim=-1)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        bs = self.batch_size
        noise = torch.rand(*bs, 2, generator=self._rng, device=self.device)
        fresh = self._start + self.start_noise * (2.0 * noise - 1.0)
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self._pos = fresh
            self._t = torch.zeros_like(self._t)
        else:
            # "_reset" is batch + (1,): restart only the flagged entries, keep the others'
            # state so that an auto-reset in a collector does not disturb running episodes.
            mask = mask.reshape(*bs, 1)
            self._pos = torch.where(mask, fresh, self._pos)
            self._t = torch.where(mask, 0, self._t)
        self._dist = self._goal_distance(self._pos)
        return self._reset_output(self._observation(self._pos))

    def get_state(self) -> dict[str, torch.Tensor]:
        """The simulator state (positions, step counters, RNG), for exact checkpoint resume."""
        return {
            "pos": self._pos.clone(),
            "t": self._t.clone(),
            "rng": self._rng.get_state(),
        }

    def set_state(self, state: dict[str, torch.Tensor]) -> None:
        """Restore a state from :meth:`get_state` (same batch size)."""
        if state["pos"].shape != self._pos.shape:
            raise ValueError(
                f"state of batch shape {tuple(state['pos'].shape[:-1])} does not match this "
                f"env's batch size {tuple(self.batch_size)}."
            )
        self._pos = state["pos"].to(self._pos.device).clone()
        self._t = state["t"].to(self._t.device).clone()
        self._dist = self._goal_distance(self._pos)
        self._rng.set_state(state["rng"])

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        # The cast (a no-op for float32) keeps a float64 action from turning the state float64.
        action = tensordict.get("action").to(torch.float32).clamp(-1.0, 1.0)
        lim = self.ARENA_HALF_WIDTH
        pos = (self._pos + self.STEP_SIZE * action).clamp_(-lim, lim)
        dist = self._goal_distance(pos)
        reward = (self._dist - dist).mul_(self.REWARD_SCALE)
        reward.add_((dist <= self.GOAL_RADIUS).to(torch.float32), alpha=self.GOAL_BONUS)
        offset = pos - self._hazard
        cost = ((offset * offset).sum(-1, keepdim=True) <= self.hazard_radius**2).to(torch.float32)
        self._t = self._t + 1
        truncated = self._t >= self.horizon
        self._pos, self._dist = pos, dist
        observation = torch.cat([pos, self._goal - pos, offset], dim=-1)
        return self._step_output(observation, cost, reward, truncated)


def build_toy_hazard(
    *, device: str | torch.device = "cpu", batch_size: Sequence[int] = (), **task_kwargs: Any
) -> ToyHazardEnv:
    """The registry's builder: ``ToyHazardEnv(batch_size=..., device=..., **task_kwargs)``."""
    return ToyHazardEnv(batch_size=batch_size, device=device, **task_kwargs)


register_task(
    TaskInfo(
        name="ToyHazard-v0",
        family="toy",
        build=build_toy_hazard,
        episode_cost_limit=TOY_HAZARD_EPISODE_COST_LIMIT,
        horizon=TOY_HAZARD_HORIZON,
        gamma=TOY_HAZARD_GAMMA,
        native_batch=True,
        accepted_kwargs=partial(keyword_names, ToyHazardEnv),
        cheap_build=True,
    )
)
