"""CollectionCostFloor: a lower bound on λ from the cost actually paid while collecting."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from coxq_torchrl.errors import missing_cost_error
from coxq_torchrl.limits import rejects_cost_limit
from coxq_torchrl.objectives.multiplier import LagrangeMultiplier

__all__ = ["CollectionCostFloor"]


def _number(name: str, value: object, *, lo: float, lo_open: bool = False) -> float:
    ok = (
        not isinstance(value, bool)
        and isinstance(value, (int, float))
        and math.isfinite(value)
        and (value > lo if lo_open else value >= lo)
    )
    if not ok:
        bound = f"> {lo:g}" if lo_open else f">= {lo:g}"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}.")
    return float(value)


def _count(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}.")
    return value


class CollectionCostFloor(nn.Module):
    r"""A PI controller on the realised collection cost that floors the Lagrange multiplier.

    COX-Q's multiplier follows the cost critic (``L_λ = λ · sg(d − Q_c)``). Early in training
    the critic estimates less cost than the policy pays, so λ falls while the realised cost per
    episode is above the limit ``D``, and the run spends past its budget line ``D × episodes``.
    This module measures what is paid and holds λ up while it is too much:

    .. math::

        \hat J &= \frac{\sum_{\text{last } W \text{ transitions}} c}{W}\ \bar L
        \qquad e = \hat J / D - 1 \\
        I &\leftarrow \min\big(λ_{\max},\ \max(0,\ I + K_i\, n\, e)\big) \\
        λ_{\text{floor}} &\leftarrow \min\Big(λ_{\max},\ \max\big(K_p\, e + I,\
            λ_{\text{floor}}\, e^{-n/τ},\ 0\big)\Big)

    ``Ĵ`` is the recent cost per episode: the mean cost of the last ``window`` collected
    transitions times ``L̄``, the mean length of the last ``length_window`` training episodes
    (``horizon`` until one ends). The budget line earns ``D`` per episode, so ``D / L̄`` per
    transition; ``e`` is the recent spending rate over that allowance, minus one. ``n`` is the
    number of transitions of the batch (``K_i`` is per transition, so the integral does not
    depend on the batch size). Summed over transitions, ``e`` is (up to the window's smoothing)
    the distance above the budget line in units of ``D / L̄``, so ``I`` is the overspend still
    to be paid back; it is clamped at 0, so savings are not banked. With ``release = τ > 0``
    the floor rises at once but falls no faster than ``e^{-n/τ}`` (off by default: on
    ``SpeedLimit1D-v0`` it cut the collection cost further and the return with it). It is the
    PID Lagrangian of Stooke et al. (2020) on the collection cost itself, used as a floor: the
    multiplier the loss applies becomes ``max(λ, λ_floor)``
    (:meth:`LagrangeMultiplier.set_floor_`), in the actor's penalty and in everything that
    reads ``loss.multiplier`` (COX exploration's rectified ``λ_in`` included). The learned λ
    and its loss are unchanged, so once the realised cost is back under ``D`` and ``I`` is paid
    back the floor is 0 and the paper's multiplier decides again. With ``kp = ki = 0`` the floor
    is 0 and training is the paper's.

    Call :meth:`update` once per collected batch (``control=False`` during a random warm-up,
    whose costs then fill the window without moving the controller), then :meth:`apply_` to
    the loss's multiplier. The state is in buffers: ``state_dict`` resumes it exactly.

    Args:
        episode_cost_limit: ``D``, the limit on an episode's undiscounted cost (``> 0``).
            The old name ``cost_limit=`` raises :class:`~coxq_torchrl.limits.RenamedKeywordError`.

    Keyword Args:
        horizon: ``T``, the episode length assumed until a training episode ends (``>= 1``).
        kp: proportional gain (``>= 0``, default 1.0).
        ki: integral gain per collected transition (``>= 0``, default 1e-3: 1000 transitions
            at twice the allowance add 1 to the integral).
        window: ``W``, the recent transitions in ``Ĵ`` (``>= 1``, default 1000).
        length_window: ended episodes in ``L̄`` (``>= 1``, default 10).
        release: ``τ``, the transitions over which a floor no longer called for decays by a
            factor e (``>= 0``, default 0: it drops at once).
        lambda_max: cap of the integral and of the floor (``> 0``, default 100).
        cost_key, done_key, step_count_key: where :meth:`update` reads the cost, the done
            flag and the episode's step count (defaults ``("next", "cost")``,
            ``("next", "done")``, ``("next", "step_count")``: TorchRL's ``StepCounter``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> floor = CollectionCostFloor(2.0, horizon=4, kp=1.0, ki=0.1, window=4, release=0)
        >>> def batch(costs, done):  # one env, len(costs) steps, last step_count 4
        ...     n = len(costs)
        ...     return TensorDict({"next": {
        ...         "cost": torch.tensor(costs).reshape(n, 1),
        ...         "done": torch.tensor(done).reshape(n, 1),
        ...         "step_count": torch.arange(1, n + 1).reshape(n, 1)}}, batch_size=[n])
        >>> # 4 transitions paying 3 with episodes of 4 steps: J = 3 / 4 * 4 = 3, e = 3/2 - 1
        >>> round(floor.update(batch([1.0, 1.0, 1.0, 0.0], [False, False, False, True])), 6)
        0.7
        >>> floor.recent_episode_cost, round(float(floor.integral), 6)  # I = 0.1 * 4 * 0.5
        (3.0, 0.2)
        >>> from coxq_torchrl.objectives import LagrangeMultiplier
        >>> lag = LagrangeMultiplier(0.5)
        >>> floor.apply_(lag).value  # max(0.5, 0.7)
        tensor(0.7000)
    """

    @rejects_cost_limit("episode_cost_limit")
    def __init__(
        self,
        episode_cost_limit: float,
        *,
        horizon: int,
        kp: float = 1.0,
        ki: float = 1e-3,
        window: int = 1000,
        length_window: int = 10,
        release: float = 0.0,
        lambda_max: float = 100.0,
        cost_key: NestedKey = ("next", "cost"),
        done_key: NestedKey = ("next", "done"),
        step_count_key: NestedKey = ("next", "step_count"),
    ) -> None:
        super().__init__()
        limit = _number("episode_cost_limit", episode_cost_limit, lo=0.0, lo_open=True)
        self.horizon = _count("horizon", horizon)
        self.kp, self.ki = _number("kp", kp, lo=0.0), _number("ki", ki, lo=0.0)
        self.window = _count("window", window)
        self.length_window = _count("length_window", length_window)
        self.release = _number("release", release, lo=0.0)
        self.lambda_max = _number("lambda_max", lambda_max, lo=0.0, lo_open=True)
        self.cost_key, self.done_key, self.step_count_key = cost_key, done_key, step_count_key
        f64 = dict(dtype=torch.float64)  # float64: the sums match a hand computation
        self.register_buffer("episode_cost_limit", torch.tensor(limit, **f64))
        self.register_buffer("costs", torch.zeros(self.window, **f64))  # ring, oldest at pos
        self.register_buffer("lengths", torch.zeros(self.length_window, **f64))
        self.register_buffer("seen", torch.zeros((), dtype=torch.long))  # transitions stored
        self.register_buffer("ended", torch.zeros((), dtype=torch.long))  # episodes ended
        self.register_buffer("integral", torch.zeros((), **f64))
        self.register_buffer("floor", torch.zeros((), **f64))

    # ------------------------------------------------------------------ readings
    @property
    def mean_episode_length(self) -> float:
        """``L̄``: the mean length of the last ``length_window`` ended episodes (``horizon``
        before any has ended)."""
        k = min(int(self.ended), self.length_window)
        return float(self.horizon) if k == 0 else float(self.lengths[:k].mean())

    @property
    def recent_episode_cost(self) -> float:
        """``Ĵ``: the recent cost per episode (NaN before any transition)."""
        n = min(int(self.seen), self.window)
        return math.nan if n == 0 else float(self.costs.sum()) / n * self.mean_episode_length

    @property
    def error(self) -> float:
        """``e = Ĵ / D − 1`` (NaN before any transition)."""
        return self.recent_episode_cost / float(self.episode_cost_limit) - 1.0

    @property
    def value(self) -> float:
        """``λ_floor`` after the last :meth:`step`."""
        return float(self.floor)

    # ------------------------------------------------------------------ updates
    @torch.no_grad()
    def observe(self, cost: Tensor, lengths: Tensor | None = None) -> None:
        """Add transitions' costs (in collection order) and the lengths of episodes that ended."""
        cost = cost.detach().reshape(-1).to(torch.float64).cpu()
        if not torch.isfinite(cost).all():
            raise ValueError(
                f"cost holds non-finite values ({cost[~torch.isfinite(cost)][:3].tolist()}); "
                "CollectionCostFloor reads the realised cost of every collected transition."
            )
        cost = cost[-self.window:]
        pos = int(self.seen) % self.window
        idx = (torch.arange(cost.numel()) + pos) % self.window
        self.costs[idx] = cost
        self.seen += cost.numel()
        if lengths is not None and lengths.numel():
            lengths = lengths.detach().reshape(-1).to(torch.float64).cpu()[-self.length_window:]
            pos = int(self.ended) % self.length_window
            idx = (torch.arange(lengths.numel()) + pos) % self.length_window
            self.lengths[idx] = lengths
            self.ended += lengths.numel()

    @torch.no_grad()
    def step(self, n_transitions: int) -> float:
        """One controller step after ``n_transitions`` new transitions; returns ``λ_floor``."""
        error = self.error
        if math.isnan(error):
            return self.value
        integral = min(self.lambda_max, max(0.0, float(self.integral) + self.ki * n_transitions
                                            * error))
        self.integral.fill_(integral)
        held = 0.0
        if self.release:
            held = float(self.floor) * math.exp(-n_transitions / self.release)
        self.floor.fill_(min(self.lambda_max, max(0.0, self.kp * error + integral, held)))
        return self.value

    def update(self, tensordict: TensorDictBase, *, control: bool = True) -> float:
        """Read one collected batch (any batch shape, time along the last batch dimension):
        :meth:`observe`, then with ``control`` a :meth:`step`. Returns ``λ_floor``.

        Raises:
            KeyError: the batch lacks the cost, done or step-count entry (named, with the fix).
            ValueError: a non-finite cost.
        """
        keys = tensordict.keys(include_nested=True)
        if self.cost_key not in keys:
            raise missing_cost_error(self.cost_key, "the batch CollectionCostFloor.update read")
        for key, what in ((self.done_key, "the done flag"),
                          (self.step_count_key, "the episode's step count (StepCounter)")):
            if key not in keys:
                raise KeyError(
                    f"CollectionCostFloor.update needs {key}, {what}, which the batch lacks; "
                    "collect from an env with safe_env_transforms(), or pass the key your env "
                    "writes (done_key=, step_count_key=)."
                )
        cost = tensordict.get(self.cost_key)
        done = tensordict.get(self.done_key)
        steps = tensordict.get(self.step_count_key)
        if tensordict.batch_dims > 1:  # time first, so the window keeps the newest steps
            cost, done, steps = (t.movedim(tensordict.batch_dims - 1, 0)
                                 for t in (cost, done, steps))
        done = done.reshape(-1).bool()
        self.observe(cost, steps.reshape(-1)[done])
        if control:
            return self.step(int(tensordict.numel()))
        return self.value

    def apply_(self, multiplier: LagrangeMultiplier) -> LagrangeMultiplier:
        """Set ``multiplier``'s floor to ``λ_floor``; returns the multiplier."""
        multiplier.set_floor_(self.value)
        return multiplier

    def extra_repr(self) -> str:
        return (f"episode_cost_limit={float(self.episode_cost_limit):g}, kp={self.kp:g}, "
                f"ki={self.ki:g}, window={self.window}, release={self.release:g}, "
                f"floor={float(self.floor):.4g}")
