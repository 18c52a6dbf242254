"""The PID Lagrange multiplier of Stooke, Achiam and Abbeel (ICML 2020)."""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import Tensor, nn

from coxq_torchrl.limits import rejects_cost_limit

__all__ = ["PIDLagrangian"]

Norm = Literal["sum", "diff", "none"]


def _nonneg(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
        math.isfinite(value) and value >= 0
    ):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
    return float(value)


def _ema(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
        raise ValueError(f"{name} must be a number in [0, 1), got {value!r}.")
    return float(value)


class PIDLagrangian(nn.Module):
    r"""λ from a PID controller on the episodic cost (Stooke et al., 2020).

    Once per policy iteration, with ``J_c`` the mean episodic cost and ``D`` the limit:

    .. math::

        e &= J_c - D \\
        I &\leftarrow \max(0,\ I + K_i\, e) \\
        P &\leftarrow a_p P + (1 - a_p)\, e \\
        C &\leftarrow a_d C + (1 - a_d)\, J_c \\
        λ &= \max\big(0,\ K_p P + I + K_d \max(0,\ C - C_{-\text{delay}})\big)

    ``C_{−delay}`` is the smoothed cost ``d_delay`` updates ago (0 before that many updates),
    so the derivative term reacts to a rising cost only. ``I`` starts at ``lambda_init`` and
    λ at 0, as in OmniSafe's ``PIDLagrangian``.

    The policy's advantage is normalised as in the paper (sum or difference normalisation):

    * ``norm="sum"``: ``(A_r − λ A_c) / (1 + λ)``; λ is not capped.
    * ``norm="diff"``: ``I`` and λ clamped to ``[0, 1]``, ``(1 − λ) A_r − λ A_c``.
    * ``norm="none"``: ``A_r − λ A_c`` with λ capped at ``lambda_max``.

    The state lives in buffers, so ``state_dict`` / ``load_state_dict`` resume it exactly.

    Args:
        episode_cost_limit: ``D``, the episodic cost limit (``>= 0``), on the mean episodic
            cost that :meth:`update` receives (not the Q-scale limit ``d`` of the off-policy
            losses). The old name ``cost_limit=`` raises
            :class:`~coxq_torchrl.limits.RenamedKeywordError`.

    Keyword Args:
        kp, ki, kd: the gains (``>= 0``; defaults 0.1, 0.01, 0.01).
        d_delay: updates between the two smoothed costs of the derivative (default 10).
        p_ema, d_ema: smoothing of the proportional error and of the cost (default 0.95).
        norm: ``"sum"`` (default), ``"diff"`` or ``"none"``.
        lambda_init: initial integral term ``I`` (default 0.001).
        lambda_max: cap of λ with ``norm="none"`` (default 100).

    Examples:
        >>> pid = PIDLagrangian(10.0, kp=1.0, ki=0.5, kd=2.0, d_delay=2, p_ema=0.5, d_ema=0.5,
        ...                     lambda_init=0.1)
        >>> [round(pid.update(c), 4) for c in (14.0, 18.0, 6.0, 10.0, 0.0)]
        [18.1, 36.1, 9.1, 4.35, 0.0]
        >>> import torch
        >>> pid.combine(torch.tensor([1.0]), torch.tensor([2.0]))  # λ = 0: A_r
        tensor([1.])
    """

    @rejects_cost_limit("episode_cost_limit")
    def __init__(
        self,
        episode_cost_limit: float,
        *,
        kp: float = 0.1,
        ki: float = 0.01,
        kd: float = 0.01,
        d_delay: int = 10,
        p_ema: float = 0.95,
        d_ema: float = 0.95,
        norm: Norm = "sum",
        lambda_init: float = 0.001,
        lambda_max: float = 100.0,
    ) -> None:
        super().__init__()
        episode_cost_limit = _nonneg("episode_cost_limit", episode_cost_limit)
        self.kp, self.ki, self.kd = _nonneg("kp", kp), _nonneg("ki", ki), _nonneg("kd", kd)
        if isinstance(d_delay, bool) or not isinstance(d_delay, int) or d_delay < 1:
            raise ValueError(f"d_delay must be an integer >= 1, got {d_delay!r}.")
        self.p_ema, self.d_ema = _ema("p_ema", p_ema), _ema("d_ema", d_ema)
        if norm not in ("sum", "diff", "none"):
            raise ValueError(f"norm must be 'sum', 'diff' or 'none', got {norm!r}.")
        self.norm = norm
        lambda_init = _nonneg("lambda_init", lambda_init)
        if not (isinstance(lambda_max, (int, float)) and lambda_max > 0):
            raise ValueError(f"lambda_max must be a number > 0, got {lambda_max!r}.")
        self.lambda_max = float(lambda_max)
        f64 = dict(dtype=torch.float64)  # float64: the sequence matches a hand computation
        self.register_buffer("episode_cost_limit", torch.tensor(episode_cost_limit, **f64))
        self.register_buffer("integral", torch.tensor(lambda_init, **f64))
        self.register_buffer("proportional", torch.tensor(0.0, **f64))
        self.register_buffer("smoothed_cost", torch.tensor(0.0, **f64))
        # smoothed costs of the last d_delay updates, oldest first (zeros before any update)
        self.register_buffer("history", torch.zeros(d_delay, **f64))
        self.register_buffer("penalty", torch.tensor(0.0, **f64))

    @property
    def multiplier(self) -> float:
        """The current λ."""
        return float(self.penalty)

    @torch.no_grad()
    def update(self, episode_cost: float) -> float:
        """One controller step on the mean episodic cost ``J_c``; returns the new λ."""
        if isinstance(episode_cost, bool) or not isinstance(episode_cost, (int, float)) or not (
            math.isfinite(episode_cost)
        ):
            raise ValueError(f"episode_cost must be a finite number, got {episode_cost!r}.")
        cost = float(episode_cost)
        error = cost - float(self.episode_cost_limit)
        integral = max(0.0, float(self.integral) + self.ki * error)
        if self.norm == "diff":
            integral = min(1.0, integral)
        proportional = self.p_ema * float(self.proportional) + (1 - self.p_ema) * error
        smoothed = self.d_ema * float(self.smoothed_cost) + (1 - self.d_ema) * cost
        derivative = max(0.0, smoothed - float(self.history[0]))
        penalty = max(0.0, self.kp * proportional + integral + self.kd * derivative)
        if self.norm == "diff":
            penalty = min(1.0, penalty)
        elif self.norm == "none":
            penalty = min(self.lambda_max, penalty)
        self.integral.fill_(integral)
        self.proportional.fill_(proportional)
        self.smoothed_cost.fill_(smoothed)
        self.history.copy_(torch.cat([self.history[1:], self.history.new_tensor([smoothed])]))
        self.penalty.fill_(penalty)
        return penalty

    def combine(self, reward_advantage: Tensor, cost_advantage: Tensor) -> Tensor:
        """The policy's advantage from ``A_r`` and ``A_c`` with the current λ and ``norm``."""
        lam = self.multiplier
        if self.norm == "sum":
            return (reward_advantage - lam * cost_advantage) / (1.0 + lam)
        if self.norm == "diff":
            return (1.0 - lam) * reward_advantage - lam * cost_advantage
        return reward_advantage - lam * cost_advantage
