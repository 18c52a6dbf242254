"""δ's macro-adaptation: the recent-cost window, the schedule and Adam on log δ (or δ).

The update rule of :class:`~coxq_torchrl.transforms.CostRecentBudget` (docs/ALGORITHM.md,
"Macro-adaptation of δ"), apart from the TorchRL ``Transform`` plumbing that feeds it from an
env's steps: the host module holds the state as registered buffers (so its ``state_dict`` keys
are ``_costs``, ``_fill``, ``_next``, ``_log_delta``, ``_adam_m``, ``_adam_v``, ``_adam_t`` and
``_collected``), and this mixin validates the settings, reads δ and the window, and takes the
Adam steps that collected transitions are owed.
"""

from __future__ import annotations

import math
import warnings
from typing import Any, Self

import torch

__all__ = ["ADAM_BETAS", "ADAM_EPS", "FROZEN_WARNING_MIN", "DeltaAdaptation", "FrozenBudgetWarning"]

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
# A budget waiting for an unfreeze nothing schedules warns after max(window, this) transitions.
FROZEN_WARNING_MIN = 1000
_NO_SCHEDULE = -1  # ``_unfreeze_after``'s value for ``unfreeze_after=None``


class FrozenBudgetWarning(UserWarning):
    """A frozen ``CostRecentBudget`` with no schedule keeps seeing collected transitions."""


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name} must be a real number, got {value!r}.")
    return float(value)


def _check(name: str, value: Any, allowed: str, ok) -> float:
    """``float(value)`` if ``ok(value)`` holds (NaN never does), else a ``ValueError``."""
    value = _number(name, value)
    if math.isnan(value) or not ok(value):
        raise ValueError(f"{name} must be in {allowed}, got {value!r}.")
    return value


class DeltaAdaptation:
    """Adapts δ from the costs of collected transitions; mixed into an ``nn.Module``.

    :meth:`_check_settings` validates and stores the settings (before the module's own
    ``__init__``), :meth:`_register_state` registers the state buffers (after it), and
    :meth:`observe` accounts a flat batch of collected costs. The rule, its sign and its
    defaults are documented on :class:`~coxq_torchrl.transforms.CostRecentBudget`.

    Examples:
        >>> from coxq_torchrl.transforms import CostRecentBudget
        >>> budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.5, window=4, frozen=False)
        >>> isinstance(budget, DeltaAdaptation)
        True
        >>> budget.observe(torch.tensor([1.0, 0.0])).recent_cost  # mean 0.5 / (1 - 0.5)
        1.0
    """

    _costs: torch.Tensor
    _fill: torch.Tensor
    _next: torch.Tensor
    _log_delta: torch.Tensor
    _adam_m: torch.Tensor
    _adam_v: torch.Tensor
    _adam_t: torch.Tensor
    _collected: torch.Tensor

    def _check_settings(
        self,
        *,
        q_cost_limit: float,
        gamma: float,
        window: int,
        lr: float,
        delta_init: float,
        delta_max: float,
        delta_min: float,
        parametrization: str,
        target: float | None,
        step_every: int,
        frozen: bool,
        unfreeze_after: int | None,
        betas: tuple[float, float],
        eps: float,
    ) -> float:
        """Validate and store the settings; returns the checked ``delta_init``."""
        self.q_cost_limit = _check(
            "q_cost_limit", q_cost_limit, "[0, inf)", lambda x: 0 <= x < math.inf
        )
        self.gamma = _check("gamma", gamma, "[0, 1)", lambda x: 0 <= x < 1)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be an integer in [1, inf), got {window!r}.")
        self.lr = _check("lr", lr, "(0, inf)", lambda x: 0 < x < math.inf)
        self.delta_max = _check("delta_max", delta_max, "(0, inf)", lambda x: 0 < x < math.inf)
        if parametrization not in ("log", "linear"):
            raise ValueError(
                f"parametrization must be 'log' or 'linear', got {parametrization!r}."
            )
        self.parametrization = parametrization
        if parametrization == "linear":
            self.delta_min = _check(
                "delta_min", delta_min, f"(0, delta_max={self.delta_max}) with 'linear'",
                lambda x: 0 < x < self.delta_max,
            )
        else:
            self.delta_min = _check(
                "delta_min", delta_min, f"[0, delta_max={self.delta_max})",
                lambda x: 0 <= x < self.delta_max,
            )
        delta_init = _check(
            "delta_init",
            delta_init,
            f"[delta_min={self.delta_min}, delta_max={self.delta_max}] and > 0",
            lambda x: 0 < x and self.delta_min <= x <= self.delta_max,
        )
        self.target = (
            self.q_cost_limit
            if target is None
            else _check("target", target, "[0, inf) or None", lambda x: 0 <= x < math.inf)
        )
        if isinstance(step_every, bool) or not isinstance(step_every, int) or step_every < 1:
            raise ValueError(f"step_every must be an integer in [1, inf), got {step_every!r}.")
        self.step_every = step_every
        if not isinstance(frozen, bool):
            raise ValueError(f"frozen must be a bool, got {frozen!r}.")
        if unfreeze_after is not None and (
            isinstance(unfreeze_after, bool)
            or not isinstance(unfreeze_after, int)
            or unfreeze_after < 0
        ):
            raise ValueError(
                f"unfreeze_after must be None or an integer in [0, inf), got {unfreeze_after!r}."
            )
        self._unfreeze_at = unfreeze_after
        if not isinstance(betas, (tuple, list)) or len(betas) != 2:
            raise ValueError(f"betas must be a pair (beta1, beta2) in [0, 1), got {betas!r}.")
        beta1 = _check("betas[0]", betas[0], "[0, 1)", lambda x: 0 <= x < 1)
        beta2 = _check("betas[1]", betas[1], "[0, 1)", lambda x: 0 <= x < 1)
        self.eps = _check("eps", eps, "(0, inf)", lambda x: 0 < x < math.inf)

        self.window = window
        self.betas = (beta1, beta2)
        self._is_frozen = frozen
        self._frozen_on_purpose = False
        # Collected transitions seen while waiting for an unfreeze that nothing schedules.
        self._frozen_seen = 0
        self._warned_frozen = False
        return delta_init

    def _register_state(self, window: int, delta_init: float) -> None:
        """Register the adaptation state as buffers of the host module (checkpointed whole).

        The counters (fill, next write position, transitions collected) and the schedule
        (frozen, unfreeze_after) are also kept as Python numbers, which the updates read: an
        update reads no tensor back to the host. Every update writes them to their buffers, and
        loading a state dict reads the buffers back (:meth:`_load_from_state_dict`).
        """
        f64 = torch.float64
        self.register_buffer("_costs", torch.zeros(window, dtype=f64))
        self.register_buffer("_fill", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_next", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_log_delta", torch.tensor(math.log(delta_init), dtype=f64))
        self.register_buffer("_adam_m", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_v", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_t", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_collected", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_frozen", torch.tensor(self._is_frozen))
        self.register_buffer("_unfreeze_after", torch.tensor(_NO_SCHEDULE, dtype=torch.int64))
        self._n_fill = self._n_next = self._n_collected = 0
        self._sync_schedule()

    # ----------------------------------------------------------------------------- read-only
    @property
    def delta(self) -> float:
        """The current exploration radius δ."""
        return math.exp(self._log_delta.item())

    def delta_tensor(self) -> torch.Tensor:
        """δ as a new 0-dim float64 tensor where the state is (nothing read back to the host)."""
        return self._log_delta.exp()

    @property
    def window_fill(self) -> int:
        """How many transitions the window holds (at most ``window``)."""
        return self._n_fill

    @property
    def collected(self) -> int:
        """How many transitions this transform has seen collected."""
        return self._n_collected

    @property
    def recent_cost(self) -> float:
        """c̄: the mean cost in the window on the Q scale (``/ (1 − γ)``); NaN while empty."""
        fill = self._n_fill
        if fill == 0:
            return math.nan
        return self._costs[:fill].mean().item() / (1.0 - self.gamma)

    # ------------------------------------------------------------------------------- control
    @property
    def frozen(self) -> bool:
        """Whether δ is held (see :meth:`freeze`, :meth:`unfreeze` and ``unfreeze_after``)."""
        return self._is_frozen

    @property
    def unfreeze_after(self) -> int | None:
        """The collected-transition count after which a frozen budget unfreezes, or ``None``."""
        return self._unfreeze_at

    def freeze(self) -> Self:
        """Stop adapting δ on purpose (the window keeps recording costs; cancels
        ``unfreeze_after``; no :class:`FrozenBudgetWarning` is raised for it).

        Returns ``self``.
        """
        self._is_frozen = True
        self._unfreeze_at = None
        self._frozen_on_purpose = True
        self._sync_schedule()
        return self

    def unfreeze(self) -> Self:
        """Resume adapting δ. Returns ``self``."""
        self._is_frozen = False
        self._frozen_on_purpose = False
        self._sync_schedule()
        return self

    def unfreeze_after_next(self, transitions: int) -> Self:
        """Hold δ for the next ``transitions`` collected transitions, then adapt it.

        Sets ``unfreeze_after`` to :attr:`collected` ``+ transitions`` (a frozen budget); with
        ``transitions=0`` the next collected transition is adapted. This is what
        :func:`~coxq_torchrl.collectors.make_collector` does with its ``init_random_frames``
        for a budget that has no schedule of its own. Returns ``self``.

        Raises:
            ValueError: ``transitions`` is not an integer ``>= 0``.
        """
        if isinstance(transitions, bool) or not isinstance(transitions, int) or transitions < 0:
            raise ValueError(f"transitions must be an integer >= 0, got {transitions!r}.")
        self._is_frozen = True
        self._unfreeze_at = self._n_collected + transitions
        self._frozen_on_purpose = False
        self._sync_schedule()
        return self

    @property
    def waits_for_unfreeze(self) -> bool:
        """Frozen with no ``unfreeze_after`` and not frozen on purpose (:meth:`freeze`): such a
        budget never adapts unless :meth:`unfreeze` is called."""
        return self._is_frozen and self._unfreeze_at is None and not self._frozen_on_purpose

    def observe(self, costs: torch.Tensor) -> Self:
        """Account collected transitions: push ``costs`` into the window (flattened, in
        order), then take the Adam steps they are owed.

        The one update of δ: an env step of the attached transform calls it with that step's
        costs, and :func:`~coxq_torchrl.collectors.make_collector` with workers calls it from
        the main process with every collected batch, one time step at a time, so that one δ
        serves every worker. Returns ``self``.

        Examples:
            >>> from coxq_torchrl.transforms import CostRecentBudget
            >>> budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8, frozen=False)
            >>> budget = budget.observe(torch.zeros(4, 1))  # 4 transitions under budget
            >>> budget.window_fill, budget.collected, budget.delta > math.e
            (4, 4, True)
        """
        if not isinstance(costs, torch.Tensor):
            raise ValueError(f"costs must be a torch.Tensor, got {type(costs).__name__}.")
        collected = costs.detach().reshape(-1)
        if collected.numel():
            self._push(collected)
            self._adam_steps(self._steps_for(collected.numel()))
        return self

    # -------------------------------------------------------------------------------- update
    def _push(self, costs: torch.Tensor) -> None:
        """Append a flat vector of costs to the ring buffer (oldest entries are overwritten)."""
        n, size, at = costs.numel(), self.window, self._n_next
        costs = costs.to(self._costs)
        window = self._costs
        if n >= size:
            # Only the latest ``size`` survive, where writing all n one by one puts them: the
            # i-th of them at (at + n + i) % size.
            start = (at + n) % size
            latest = costs[-size:]
            window[start:] = latest[: size - start]
            window[:start] = latest[size - start :]
        elif at + n <= size:
            window[at : at + n] = costs
        else:
            head = size - at
            window[at:] = costs[:head]
            window[: n - head] = costs[head:]
        self._n_next = (at + n) % size
        self._n_fill = min(size, self._n_fill + n)
        self._next.fill_(self._n_next)
        self._fill.fill_(self._n_fill)

    def _steps_for(self, n: int) -> int:
        """Adam steps owed for ``n`` newly collected transitions (advances the count)."""
        before = self._n_collected
        self._n_collected = before + n
        self._collected.fill_(self._n_collected)
        first = before + 1
        if self._is_frozen:
            if self._unfreeze_at is None or before + n <= self._unfreeze_at:
                self._warn_if_never_unfreezing(n)
                return 0
            # The transitions after the unfreeze_after-th are the first adapted ones.
            first = max(first, self._unfreeze_at + 1)
            self._is_frozen = False
            self._sync_schedule()
        last = before + n
        every = self.step_every
        # Transition k (1-based) triggers a step when k is a multiple of step_every.
        return last // every - (first - 1) // every

    def _warn_if_never_unfreezing(self, n: int) -> None:
        if not self.waits_for_unfreeze or self._warned_frozen:
            return
        self._frozen_seen += n
        threshold = max(self.window, FROZEN_WARNING_MIN)
        if self._frozen_seen >= threshold:
            self._warned_frozen = True
            warnings.warn(
                f"{type(self).__name__} has seen {self._frozen_seen} collected transitions while "
                f"frozen, with no unfreeze_after: δ stays at {self.delta:.4g}. It is created "
                "frozen so that spec checks and demo rollouts do not move δ; to adapt δ while "
                "training, pass unfreeze_after=<warm-up transitions> (0: from the first), "
                "call .unfreeze() when learning starts, or give it to make_collector(budget=), "
                "which starts it when init_random_frames end. To keep δ fixed on purpose, "
                "call .freeze().",
                FrozenBudgetWarning,
                stacklevel=2,
            )

    def _adam_param(self) -> torch.Tensor:
        """The 0-dim tensor ``torch.optim.Adam`` steps: log δ itself (``"log"``) or a δ
        scratch tensor (``"linear"``, written back to log δ after the steps)."""
        if self.parametrization == "log":
            return self._log_delta
        scratch = self.__dict__.get("_delta_scratch")
        if scratch is None or scratch.device != self._log_delta.device:
            scratch = torch.empty((), dtype=self._log_delta.dtype, device=self._log_delta.device)
            self.__dict__["_delta_scratch"] = scratch
        return scratch.copy_(self._log_delta.exp())

    def _optimizer(self, param: torch.Tensor) -> torch.optim.Adam:
        """``torch.optim.Adam`` over ``param``, its state the ``_adam_*`` buffers themselves.

        Held outside the module (rebuilt when the buffers are replaced, by ``.to()`` say), so
        the state dict stays the buffers' and a checkpoint holds no optimizer object.
        """
        tensors = (param, self._adam_m, self._adam_v, self._adam_t)
        cached = self.__dict__.get("_adam")
        if cached is not None and all(a is b for a, b in zip(cached[1], tensors, strict=True)):
            return cached[0]
        # Adam reads its step count (``_adam_t``, on the CPU with the env's data here) as a
        # Python number; a CPU tensor's value is read without waiting on any device.
        optimizer = torch.optim.Adam(
            [param], lr=self.lr, betas=self.betas, eps=self.eps, foreach=False
        )
        # Adam's per-parameter state, as it would create it, but living in the buffers: Adam
        # updates exp_avg, exp_avg_sq and step in place.
        optimizer.state[param] = {
            "step": self._adam_t, "exp_avg": self._adam_m, "exp_avg_sq": self._adam_v,
        }
        param.grad = torch.zeros_like(param)
        self.__dict__["_adam"] = (optimizer, tensors)
        return optimizer

    def _adam_steps(self, n: int) -> None:
        """``n`` sequential Adam steps for L = δ (c̄ − d*), c̄ fixed, each followed by the clamp.

        ``torch.optim.Adam`` on a 0-dim float64 parameter, the gradient written by hand:
        ∂L/∂log δ = δ (c̄ − d*) (``"log"``) or ∂L/∂δ = c̄ − d* (``"linear"``). Nothing is read
        back to the host.
        """
        fill = self._n_fill
        if n == 0 or fill == 0:
            return
        excess = self._costs[:fill].mean() / (1.0 - self.gamma) - self.target
        linear = self.parametrization == "linear"
        if linear:
            lo, hi = self.delta_min, self.delta_max
        else:
            lo = math.log(self.delta_min) if self.delta_min > 0 else None
            hi = math.log(self.delta_max)
        param = self._adam_param()
        optimizer = self._optimizer(param)
        grad = param.grad
        with torch.no_grad():
            if linear:
                grad.copy_(excess)
            for _ in range(n):
                if not linear:
                    torch.mul(param.exp(), excess, out=grad)
                optimizer.step()
                param.clamp_(lo, hi)
            if linear:
                self._log_delta.copy_(param.log())

    # ------------------------------------------------------------------------- checkpointing
    def _sync_schedule(self) -> None:
        """Write the schedule's Python mirror into its buffers (what ``state_dict`` saves)."""
        self._frozen.fill_(self._is_frozen)
        self._unfreeze_after.fill_(_NO_SCHEDULE if self._unfreeze_at is None else self._unfreeze_at)

    def _load_from_state_dict(
        self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys,
        error_msgs,
    ) -> None:
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )
        self._n_fill = int(self._fill.item())
        self._n_next = int(self._next.item())
        self._n_collected = int(self._collected.item())
        self._is_frozen = bool(self._frozen.item())
        after = int(self._unfreeze_after.item())
        self._unfreeze_at = None if after == _NO_SCHEDULE else after
        self.__dict__.pop("_adam", None)
