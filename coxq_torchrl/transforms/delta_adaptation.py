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
from typing import Any, Self

import torch

__all__ = ["ADAM_BETAS", "ADAM_EPS", "DeltaAdaptation"]

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8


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
        >>> budget = CostRecentBudget(cost_limit=2.0, gamma=0.5, window=4, frozen=False)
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
        cost_limit: float,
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
        self.cost_limit = _check("cost_limit", cost_limit, "[0, inf)", lambda x: 0 <= x < math.inf)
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
            self.cost_limit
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
        self.unfreeze_after = unfreeze_after
        if not isinstance(betas, (tuple, list)) or len(betas) != 2:
            raise ValueError(f"betas must be a pair (beta1, beta2) in [0, 1), got {betas!r}.")
        beta1 = _check("betas[0]", betas[0], "[0, 1)", lambda x: 0 <= x < 1)
        beta2 = _check("betas[1]", betas[1], "[0, 1)", lambda x: 0 <= x < 1)
        self.eps = _check("eps", eps, "(0, inf)", lambda x: 0 < x < math.inf)

        self.window = window
        self.betas = (beta1, beta2)
        self.frozen = frozen
        return delta_init

    def _register_state(self, window: int, delta_init: float) -> None:
        """Register the adaptation state as buffers of the host module (checkpointed whole)."""
        f64 = torch.float64
        self.register_buffer("_costs", torch.zeros(window, dtype=f64))
        self.register_buffer("_fill", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_next", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_log_delta", torch.tensor(math.log(delta_init), dtype=f64))
        self.register_buffer("_adam_m", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_v", torch.zeros((), dtype=f64))
        self.register_buffer("_adam_t", torch.zeros((), dtype=torch.int64))
        self.register_buffer("_collected", torch.zeros((), dtype=torch.int64))

    # ----------------------------------------------------------------------------- read-only
    @property
    def delta(self) -> float:
        """The current exploration radius δ."""
        return math.exp(self._log_delta.item())

    @property
    def window_fill(self) -> int:
        """How many transitions the window holds (at most ``window``)."""
        return int(self._fill.item())

    @property
    def collected(self) -> int:
        """How many transitions this transform has seen collected."""
        return int(self._collected.item())

    @property
    def recent_cost(self) -> float:
        """c̄: the mean cost in the window on the Q scale (``/ (1 − γ)``); NaN while empty."""
        fill = self.window_fill
        if fill == 0:
            return math.nan
        return self._costs[:fill].mean().item() / (1.0 - self.gamma)

    # ------------------------------------------------------------------------------- control
    def freeze(self) -> Self:
        """Stop adapting δ (the window keeps recording costs; cancels ``unfreeze_after``).

        Returns ``self``.
        """
        self.frozen = True
        self.unfreeze_after = None
        return self

    def unfreeze(self) -> Self:
        """Resume adapting δ. Returns ``self``."""
        self.frozen = False
        return self

    def observe(self, costs: torch.Tensor) -> Self:
        """Account transitions collected elsewhere: push ``costs`` into the window (flattened,
        in order), then take the Adam steps they are owed, exactly as an env step of that many
        transitions does.

        This is how one δ serves several collector processes: the budget lives in the main
        process, unattached to the workers' envs, and is fed each collected batch one time step
        at a time (:func:`~coxq_torchrl.collectors.make_collector` does it). Returns ``self``.

        Examples:
            >>> from coxq_torchrl.transforms import CostRecentBudget
            >>> budget = CostRecentBudget(cost_limit=2.0, gamma=0.99, window=8, frozen=False)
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
        n = costs.numel()
        size = self.window
        if n >= size:
            # Only the latest ``size`` survive; the write position advances as if all n were
            # written one by one.
            start = (self._next.item() + n) % size
            idx = (torch.arange(size, device=self._costs.device) + start) % size
            self._costs[idx] = costs[-size:].to(self._costs)
        else:
            idx = (torch.arange(n, device=self._costs.device) + self._next.item()) % size
            self._costs[idx] = costs.to(self._costs)
        self._next.fill_((self._next.item() + n) % size)
        self._fill.fill_(min(size, self._fill.item() + n))

    def _steps_for(self, n: int) -> int:
        """Adam steps owed for ``n`` newly collected transitions (advances the count)."""
        before = self._collected.item()
        self._collected.fill_(before + n)
        first = before + 1
        if self.frozen:
            if self.unfreeze_after is None or before + n <= self.unfreeze_after:
                return 0
            # The transitions after the unfreeze_after-th are the first adapted ones.
            first = max(first, self.unfreeze_after + 1)
            self.frozen = False
        last = before + n
        every = self.step_every
        # Transition k (1-based) triggers a step when k is a multiple of step_every.
        return last // every - (first - 1) // every

    def _adam_steps(self, n: int) -> None:
        """``n`` sequential Adam steps for L = δ (c̄ − d*), c̄ fixed, each followed by the clamp."""
        fill = self._fill.item()
        if n == 0 or fill == 0:
            return
        excess = self._costs[:fill].mean().item() / (1.0 - self.gamma) - self.target
        beta1, beta2 = self.betas
        lr, eps = self.lr, self.eps
        linear = self.parametrization == "linear"
        lo, hi = self.delta_min, self.delta_max
        if linear:
            x = math.exp(self._log_delta.item())
        else:
            x = self._log_delta.item()
            lo = math.log(lo) if lo > 0 else -math.inf
            hi = math.log(hi)
        m = self._adam_m.item()
        v = self._adam_v.item()
        t = self._adam_t.item()
        for _ in range(n):
            grad = excess if linear else math.exp(x) * excess
            t += 1
            m = beta1 * m + (1.0 - beta1) * grad
            v = beta2 * v + (1.0 - beta2) * grad * grad
            # torch.optim.Adam's arithmetic: lr / bc1 * m / (sqrt(v) / sqrt(bc2) + eps).
            bias1 = 1.0 - beta1**t
            bias2 = 1.0 - beta2**t
            x -= (lr / bias1) * m / (math.sqrt(v) / math.sqrt(bias2) + eps)
            x = min(max(x, lo), hi)
        self._log_delta.fill_(math.log(x) if linear else x)
        self._adam_m.fill_(m)
        self._adam_v.fill_(v)
        self._adam_t.fill_(t)
