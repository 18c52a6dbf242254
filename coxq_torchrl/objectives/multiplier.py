"""LagrangeMultiplier: a learnable λ >= 0 for a cost constraint, its projection and its loss."""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor, nn

__all__ = ["LagrangeMultiplier"]

Parametrisation = Literal["log", "linear"]


class LagrangeMultiplier(nn.Module):
    r"""The Lagrange multiplier of a constraint ``E[Q_c] <= d``, trained by gradient descent.

    docs/ALGORITHM.md ("Actor, entropy, multiplier"). One scalar parameter ``m`` whose meaning
    depends on the parametrisation:

    * ``"log"``: ``λ = exp(m)`` (always > 0), optionally ``m >= log_lambda_min``;
    * ``"linear"``: ``λ = m``, projected onto ``[0, lambda_max]``.

    :meth:`set_floor_` holds the λ the loss applies at a lower bound without touching ``m``
    (:class:`~coxq_torchrl.objectives.CollectionCostFloor` sets it from the realised cost).

    Its loss, :meth:`loss`, is ``L_λ = f(m) · sg(d − Q_c)`` with ``f(m) = exp(m)`` or ``m``: a
    descent step on it raises λ while the cost value ``Q_c`` exceeds the limit ``d`` and lowers
    it otherwise (the dual ascent of the Lagrangian). The linear form's gradient is the slack
    even at the clamp; :meth:`project_` (or reading :attr:`value`) puts λ back into range,
    as SAC clamps ``log α`` when it is read. Any loss with a cost constraint can hold one;
    :class:`~coxq_torchrl.objectives.TQCCostLoss` does (``loss.lagrange``).

    Args:
        lambda_init: initial λ (default 1.0; ``> 0`` for ``"log"``, in ``[0, lambda_max]`` for
            ``"linear"``).

    Keyword Args:
        parametrisation: ``"log"`` (default) or ``"linear"``.
        lambda_max: upper bound of the linear λ (default 100, ``> 0``).
        log_lambda_min: lower bound of ``m = log λ`` with ``"log"`` (default ``None``: none).
        device: where the parameter lives.

    Examples:
        >>> import torch
        >>> lag = LagrangeMultiplier(2.0)
        >>> lag.value
        tensor(2.)
        >>> cost_value, q_cost_limit = torch.tensor([3.0, 1.0]), torch.tensor(1.0)
        >>> loss = lag.loss(cost_value, q_cost_limit).mean()  # exp(m) · mean(d − Q_c) = 2 · (−1)
        >>> loss.backward()
        >>> lag.param.grad  # descent raises m: the cost is over the limit on average
        tensor(-2.)
        >>> linear = LagrangeMultiplier(0.5, parametrisation="linear", lambda_max=1.0)
        >>> with torch.no_grad():
        ...     _ = linear.param.fill_(3.0)
        >>> linear.value  # projected onto [0, lambda_max]
        tensor(1.)
    """

    def __init__(
        self,
        lambda_init: float = 1.0,
        *,
        parametrisation: Parametrisation = "log",
        lambda_max: float = 100.0,
        log_lambda_min: float | None = None,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        if parametrisation not in ("log", "linear"):
            raise ValueError(
                f"parametrisation must be 'log' or 'linear', got {parametrisation!r}."
            )
        if not (isinstance(lambda_max, (int, float)) and 0 < lambda_max < math.inf):
            raise ValueError(f"lambda_max must be a finite number > 0, got {lambda_max!r}.")
        if not (isinstance(lambda_init, (int, float)) and math.isfinite(lambda_init)):
            raise ValueError(f"lambda_init must be a finite number, got {lambda_init!r}.")
        if parametrisation == "log" and not lambda_init > 0:
            raise ValueError(
                f"lambda_init must be > 0 with multiplier='log' (λ = exp(m)), got "
                f"{lambda_init!r}; use multiplier='linear' for λ = 0."
            )
        if parametrisation == "linear" and not 0 <= lambda_init <= lambda_max:
            raise ValueError(
                f"lambda_init must be in [0, lambda_max={lambda_max}] with "
                f"multiplier='linear', got {lambda_init!r}."
            )
        if log_lambda_min is not None and not (
            isinstance(log_lambda_min, (int, float)) and math.isfinite(log_lambda_min)
        ):
            raise ValueError(
                f"log_lambda_min must be None or a finite number, got {log_lambda_min!r}."
            )
        if (
            log_lambda_min is not None
            and parametrisation == "log"
            and math.log(lambda_init) < log_lambda_min
        ):
            raise ValueError(
                f"lambda_init={lambda_init!r} is below exp(log_lambda_min={log_lambda_min!r})."
            )
        self.parametrisation: Parametrisation = parametrisation
        self.log_lambda_min = None if log_lambda_min is None else float(log_lambda_min)
        init = math.log(lambda_init) if parametrisation == "log" else float(lambda_init)
        self.param = nn.Parameter(torch.tensor(init, device=device))
        self.register_buffer("lambda_max", torch.tensor(float(lambda_max), device=device))
        # A lower bound set from outside (CollectionCostFloor); 0 leaves λ as learned. Not
        # saved with the multiplier: whoever sets it keeps its own state and sets it again.
        self.register_buffer("floor", torch.zeros((), device=device), persistent=False)

    @property
    def value(self) -> Tensor:
        """λ now (detached, 0-dim): ``max(f(m), floor)``; a linear λ is projected first."""
        learned = self.learned
        return torch.maximum(learned, self.floor.to(learned.dtype))

    @property
    def learned(self) -> Tensor:
        """λ as the multiplier's own loss has trained it (``f(m)``, no floor; detached)."""
        with torch.no_grad():
            if self.parametrisation == "log":
                return self.param.exp()
            self.project_()
            return self.param.detach().clone()

    def set_floor_(self, floor: float) -> None:
        """Hold :attr:`value` at ``floor`` or above (``>= 0``; 0 removes the floor). The
        multiplier's loss and parameter are unaffected."""
        if isinstance(floor, bool) or not isinstance(floor, (int, float)) or not (
            math.isfinite(floor) and floor >= 0
        ):
            raise ValueError(f"floor must be a finite number >= 0, got {floor!r}.")
        self.floor.fill_(float(floor))

    def forward(self) -> Tensor:
        """λ now, as :attr:`value`."""
        return self.value

    def project_(self) -> None:
        """Clamp ``m`` in place: linear λ onto ``[0, lambda_max]``, log form to ``log_lambda_min``.

        Call it after the multiplier's optimiser step; reading :attr:`value` also does.
        """
        with torch.no_grad():
            if self.parametrisation == "linear":
                self.param.clamp_(0.0, self.lambda_max)
            elif self.log_lambda_min is not None:
                self.param.clamp_(min=self.log_lambda_min)

    def loss(self, cost_value: Tensor, q_cost_limit: Tensor | float) -> Tensor:
        """``L_λ = f(m) · sg(d − Q_c)`` per entry of ``cost_value`` (not reduced)."""
        slack = (q_cost_limit - cost_value).detach()
        if self.parametrisation == "log":
            return self.param.exp() * slack
        return self.param * slack

    def extra_repr(self) -> str:
        return f"parametrisation={self.parametrisation!r}, value={self.value.item():.4g}"
