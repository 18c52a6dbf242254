"""``CollectionBudgetLedger``: what is left of a run's collection budget, and how fast it goes."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.transforms.cost_signal import transition_costs

__all__ = ["CollectionBudgetLedger"]


def _check_positive(
    name: str, value, *, integer: bool = False, zero: bool = False
) -> float | int:
    """``value`` as a float (> 0) or an int (>= 1, or >= 0 with ``zero``); a ``ValueError``
    naming ``name`` otherwise."""
    kind = int if integer else (int, float)
    if (
        isinstance(value, bool)
        or not isinstance(value, kind)
        or not math.isfinite(value)
        or value < 0
        or (value == 0 and not zero)
    ):
        what = f"an integer >= {0 if zero else 1}" if integer else "a finite number > 0"
        raise ValueError(f"{name} must be {what}, got {value!r}.")
    return value if integer else float(value)


class CollectionBudgetLedger(Transform):
    r"""Keep the run's collection-budget ledger and write it into every step's output.

    Beyond the paper. A run promises that its cumulative collection cost stays within the
    budget line, ``D`` per training episode, and (the speed-limit results' second test) that no
    stretch of it spends much more than ``D`` per episode. This transform keeps both numbers
    for the env it is attached to, pooled over the env's batch (all copies together), from
    every transition it emits, the random warm-up's included:

    .. math::

        \text{left} = D \cdot E_{begun} - \sum c, \qquad
        \text{recent} = \bar c_W \cdot \bar L

    with ``E_begun`` the episodes begun so far (the running ones included: each has its
    ``D`` from its first step), ``c̄_W`` the mean cost of the last ``window`` transitions and
    ``L̄`` the mean episode length so far (``horizon`` before any episode has ended), so that
    ``recent`` is the recent cost per episode. It writes ``left_key`` and ``recent_key``
    (float32, shaped like the cost, the same value for every copy) where the policy reads
    them: :class:`~coxq_torchrl.modules.EpisodeBudgetShield` with ``trigger="ledger"`` falls
    back wherever ``left <= 0`` or ``recent >= ρ D``.

    Savings are banked: an episode that spends less than ``D`` leaves the difference to later
    ones, the warm-up's included, which is what lets a run pay for the costly episodes that
    teach its critics where the cost lies without going over its line.

    ``rate_start`` keeps the run's first transitions (the random warm-up's) out of the recent
    mean, not out of ``left``: a warm-up that paid nothing would otherwise fill the window with
    zeros, so that the first learned steps above the limit move ``recent`` slowly and the
    first learned episodes spend the window's share at once. From ``rate_start`` on the mean is
    over the learned transitions only (fewer than ``window`` at first), so the rate test is
    strictest while the critics have seen least.

    The ledger's counters are buffers (part of the transform's ``state_dict``, hence of a
    checkpoint). An env that evaluates or demonstrates should not carry it.

    Args:
        episode_cost_limit: ``D`` (``> 0``).

    Keyword Args:
        horizon: the episode length assumed before any episode has ended (``>= 1``).
        window: ``W``, transitions (all copies) in the recent mean (default 1000).
        rate_start: transitions (all copies) collected before the recent mean starts counting
            (default 0; the warm-up's frames to leave its zero-cost transitions out).
        cost_key: the per-step cost (default ``"cost"``, an observation entry).
        left_key: where ``left`` goes (default ``"budget_left"``).
        recent_key: where ``recent`` goes (default ``"recent_episode_cost"``).

    Examples:
        >>> import torch
        >>> from coxq_torchrl.envs import make_env
        >>> env = make_env("SpeedLimit1D-v0", num_envs=2, seed=0)
        >>> env = env.append_transform(CollectionBudgetLedger(5.0, horizon=200, window=400))
        >>> td = env.rollout(200, lambda td: td.set("action", torch.ones(2, 1)))
        >>> spent = float(td["next", "cost"].sum())  # full throttle: 187 per episode
        >>> spent, float(td["next", "budget_left"][0, -1])  # 2 episodes x 5 - 374
        (374.0, -364.0)
        >>> float(td["next", "recent_episode_cost"][0, -1])  # 400 steps: all the cost, x 200
        187.0
    """

    def __init__(
        self,
        episode_cost_limit: float,
        *,
        horizon: int,
        window: int = 1000,
        rate_start: int = 0,
        cost_key: NestedKey = "cost",
        left_key: NestedKey = "budget_left",
        recent_key: NestedKey = "recent_episode_cost",
    ) -> None:
        super().__init__(in_keys=[cost_key], out_keys=[left_key, recent_key])
        self.episode_cost_limit = _check_positive("episode_cost_limit", episode_cost_limit)
        self.horizon = _check_positive("horizon", horizon, integer=True)
        self.window = _check_positive("window", window, integer=True)
        self.rate_start = _check_positive("rate_start", rate_start, integer=True, zero=True)
        self.cost_key, self.left_key, self.recent_key = cost_key, left_key, recent_key
        f64 = torch.float64
        self.register_buffer("_spent", torch.zeros((), dtype=f64))
        self.register_buffer("_begun", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_ended", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_ended_frames", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_costs", torch.zeros(window, dtype=f64))
        self.register_buffer("_fill", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_next", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_steps", torch.zeros(0, dtype=torch.int64))
        self.register_buffer("_seen", torch.zeros((), dtype=torch.int64))

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # The per-copy step counters take the env's batch size, unknown until the first reset.
        steps = state_dict.get(prefix + "_steps")
        if steps is not None:
            self._steps = torch.zeros_like(steps)
        if prefix + "_seen" not in state_dict and self.rate_start == 0:
            # A state dict from before rate_start existed; at rate_start 0 the count is unused.
            state_dict[prefix + "_seen"] = torch.zeros((), dtype=torch.int64)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ the ledger

    @property
    def budget_left(self) -> float:
        """``D · (episodes begun) − Σ c``: what the run may still spend within its line."""
        return float(self.episode_cost_limit * int(self._begun) - float(self._spent))

    @property
    def recent_episode_cost(self) -> float:
        """The mean cost of the last ``window`` transitions times the mean episode length."""
        fill = int(self._fill)
        if fill == 0:
            return 0.0
        ended = int(self._ended)
        length = self.horizon if ended == 0 else int(self._ended_frames) / ended
        return float(self._costs[:fill].mean()) * length

    def _observe(
        self, costs: torch.Tensor, done: torch.Tensor | None, moved: torch.Tensor | None = None
    ) -> None:
        costs = costs.detach().to(torch.float64).reshape(-1).cpu()
        steps = self._episode_steps(costs.numel())
        if moved is not None:  # a partial step: only the copies that moved collected anything
            moved = moved.cpu()
            steps = steps + moved
            costs = costs[moved]
            done = None if done is None else done.cpu() & moved
        else:
            steps = steps + 1
        self._spent += costs.sum()
        seen = int(self._seen)
        self._seen += costs.numel()
        if seen < self.rate_start:  # the warm-up's transitions count for the line only
            costs = costs[max(0, self.rate_start - seen):]
        n = costs.numel()
        idx = (int(self._next) + torch.arange(n)) % self.window
        if n >= self.window:  # only the last ``window`` survive
            idx, costs = idx[-self.window:], costs[-self.window:]
        self._costs[idx] = costs
        self._next.fill_((int(self._next) + n) % self.window)
        self._fill.fill_(min(self.window, int(self._fill) + n))
        if done is not None:
            done = done.cpu()
            self._ended += int(done.sum())
            self._ended_frames += int(steps[done].sum())
            steps = torch.where(done, 0, steps)
        self._steps = steps

    def _episode_steps(self, n: int) -> torch.Tensor:
        if self._steps.numel() != n:
            self._steps = torch.zeros(n, dtype=torch.int64)
        return self._steps

    def _write(self, tensordict: TensorDictBase, shape: torch.Size) -> TensorDictBase:
        device = tensordict.device
        tensordict.set(self.left_key, torch.full(shape, self.budget_left, device=device))
        tensordict.set(self.recent_key, torch.full(shape, self.recent_episode_cost,
                                                   device=device))
        return tensordict

    # ------------------------------------------------------------------ Transform

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        cost, moved = transition_costs(tensordict, next_tensordict, self.cost_key,
                                       "CollectionBudgetLedger")
        done = next_tensordict.get("done", None)
        self._observe(cost, None if done is None else done.reshape(-1).bool(), moved)
        return self._write(next_tensordict, cost.shape)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        batch = tensordict_reset.batch_size
        mask = None if tensordict is None else tensordict.get("_reset", None)
        n = batch.numel()
        begun = n if mask is None else int(mask.reshape(n, -1).any(-1).sum())
        self._begun += begun
        if mask is None:
            self._steps = torch.zeros(batch.numel(), dtype=torch.int64)
        cost = tensordict_reset.get(self.cost_key, None)
        shape = cost.shape if cost is not None else torch.Size((*batch, 1))
        return self._write(tensordict_reset, shape)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            "CollectionBudgetLedger keeps the ledger of the transitions an env collects; it is "
            "an env transform and cannot be applied to stored data (e.g. in a replay buffer)."
        )

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.cost_key not in observation_spec.keys(True, True):
            raise missing_cost_error(self.cost_key, "the environment's observation spec")
        cost_spec = observation_spec[self.cost_key]
        for key in (self.left_key, self.recent_key):
            observation_spec[key] = Unbounded(
                shape=cost_spec.shape, dtype=torch.float32, device=cost_spec.device)
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(episode_cost_limit={self.episode_cost_limit}, "
            f"horizon={self.horizon}, window={self.window}, rate_start={self.rate_start}, "
            f"budget_left={self.budget_left:.4g}, "
            f"recent_episode_cost={self.recent_episode_cost:.4g})"
        )
