"""Value bounds read off the critic ensembles (docs/ALGORITHM.md, "Bounds from the critics").

One set of functions for the actor loss, the multiplier and the exploration module, so every
consumer agrees on what "the cost value" is; with the bounds' gradients w.r.t. the quantiles in
closed form, which exploration pulls back through the critics without autograd. Inputs are
critic outputs with the critic dim first and the quantile dim last (``q_NBM``); outputs drop
both (shape ``B``). Ensemble spreads use the
population standard deviation by default (``correction=0``, the authors' velocity code), which
stays defined for a single critic; ``correction=1`` is the sample standard deviation of their
navigation and driving code.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

# d = (D / T) / (1 − γ) lives with the two limits' names, below every layer (envs use it too).
from coxq_torchrl.limits import episodic_to_q_limit

__all__ = [
    "cvar_tail_size",
    "reward_mean",
    "reward_upper_bound",
    "cost_cvar",
    "cost_lower_bound",
    "cost_mean",
    "cost_tail_mean",
    "episodic_to_q_limit",
    "reward_upper_bound_grad",
    "cost_lower_bound_grad",
    "cost_mean_grad",
    "bound_cotangents",
]


def cvar_tail_size(num_quantiles: int, fraction: float) -> int:
    """Number of upper quantile slots in the CVaR tail: ``ceil(fraction · M)``.

    Examples:
        >>> cvar_tail_size(25, 13 / 25), cvar_tail_size(32, 0.5), cvar_tail_size(1, 0.5)
        (13, 16, 1)
    """
    if not (isinstance(fraction, (int, float)) and 0 < fraction <= 1):
        raise ValueError(f"cvar fraction must be in (0, 1], got {fraction!r}.")
    if num_quantiles < 1:
        raise ValueError(f"num_quantiles must be >= 1, got {num_quantiles}.")
    # The epsilon keeps 13/25 * 25 at 13 whatever the float rounding of the product.
    return max(1, math.ceil(fraction * num_quantiles - 1e-9))


def reward_mean(q_NBM: Tensor) -> Tensor:
    """``Q_r^mean``: mean over critics and quantiles (the actor's reward value)."""
    return q_NBM.mean(dim=(0, -1))


def _slots(q_NBM: Tensor, fraction: float, tail: str = "upper") -> Tensor:
    """The upper (or lower) ``ceil(fraction · M)`` quantile slots, by index."""
    k = cvar_tail_size(q_NBM.shape[-1], fraction)
    if tail == "upper":
        return q_NBM if k == q_NBM.shape[-1] else q_NBM[..., q_NBM.shape[-1] - k :]
    if tail == "lower":
        return q_NBM[..., :k]
    raise ValueError(f"tail must be 'upper' or 'lower', got {tail!r}.")


def reward_upper_bound(
    q_NBM: Tensor,
    beta: float,
    *,
    correction: int = 0,
    spread: str = "critic_means",
    fraction: float = 1.0,
) -> Tensor:
    """``Q_r^UB``, the epistemic upper bound over the ensemble used for optimistic exploration.

    ``spread="critic_means"`` (default, the velocity form): ``mean_n m_n + β_r · std_n m_n`` with
    ``m_n`` critic ``n``'s mean over the slots. ``spread="per_slot"`` (the navigation and driving
    form): ``mean_i (mean_n q_ni + β_r · std_n q_ni)`` over the slots ``i``. The slots are the
    upper ``fraction`` of the quantile slots (default all). ``correction`` is the std's
    correction (0: population, 1: sample).

    Examples:
        >>> import torch
        >>> q = torch.tensor([[[1.0, 3.0]], [[3.0, 5.0]]])  # critic means 2 and 4
        >>> reward_upper_bound(q, beta=4.0)  # 3 + 4 * 1
        tensor([7.])
        >>> reward_upper_bound(q, beta=4.0, correction=1)  # 3 + 4 * sqrt(2)
        tensor([8.6569])
    """
    q_NBM = _slots(q_NBM, fraction)
    if spread == "critic_means":
        m_NB = q_NBM.mean(dim=-1)
        return m_NB.mean(dim=0) + beta * m_NB.std(dim=0, correction=correction)
    if spread == "per_slot":
        return (q_NBM.mean(dim=0) + beta * q_NBM.std(dim=0, correction=correction)).mean(-1)
    raise ValueError(f"spread must be 'critic_means' or 'per_slot', got {spread!r}.")


def cost_tail_mean(q_NBM: Tensor, fraction: float, tail: str = "upper") -> Tensor:
    """Mean over critics and over the upper (or lower) ``fraction`` of quantile slots.

    ``tail="upper"`` is :func:`cost_cvar`; ``tail="lower"`` the optimistic mean over the lowest
    slots that the authors' ORAC ablation uses.

    Examples:
        >>> import torch
        >>> q = torch.arange(4.0).reshape(1, 1, 4)
        >>> cost_tail_mean(q, 0.5, "lower")  # slots 0 and 1
        tensor([0.5000])
    """
    return _slots(q_NBM, fraction, tail).mean(dim=(0, -1))


def cost_cvar(q_NBM: Tensor, fraction: float) -> Tensor:
    """``Q_c^CVaR``: mean over critics and over the upper ``fraction`` of quantile slots.

    Slots are taken by index (slot ``i`` stands for ``τ_i``), the upper ``ceil(fraction·M)``
    of them. This is the cost value used by the actor, the multiplier and the exploration cap.

    Examples:
        >>> import torch
        >>> q = torch.arange(4.0).reshape(1, 1, 4)  # one critic, slots 0..3
        >>> cost_cvar(q, 0.5)  # mean of slots 2 and 3
        tensor([2.5000])
    """
    return cost_tail_mean(q_NBM, fraction, "upper")


def cost_lower_bound(
    q_NBM: Tensor, fraction: float, beta: float, *, correction: int = 0, tail: str = "upper"
) -> Tensor:
    """``Q_c^LB``: over the chosen slots, the mean of ``mean_n − β_c · std_n`` per slot.

    The slots are the upper ``fraction`` of the quantile slots (the CVaR tail, default) or the
    lower one (``tail="lower"``: the driving preset and the authors' ORAC ablation).
    ``correction`` is the std's correction (0: population, 1: sample).

    Examples:
        >>> import torch
        >>> q = torch.tensor([[[0.0, 2.0]], [[0.0, 4.0]]])  # tail slot 1: values 2 and 4
        >>> cost_lower_bound(q, 0.5, beta=3.0)  # 3 - 3 * 1
        tensor([0.])
    """
    tail_NBT = _slots(q_NBM, fraction, tail)
    per_slot_BT = tail_NBT.mean(dim=0) - beta * tail_NBT.std(dim=0, correction=correction)
    return per_slot_BT.mean(dim=-1)


def cost_mean(q_NBM: Tensor) -> Tensor:
    """``Q_c^mean``: mean over critics and all quantiles."""
    return q_NBM.mean(dim=(0, -1))


def _spread_grad(x_N: Tensor, beta: float, correction: int) -> Tensor:
    """``∂/∂x_n [mean_n x + β · std_n x]`` along dim 0, 0 from the std where it is 0.

    ``∂std/∂x_n = (x_n − x̄) / ((N − correction) · std)``; at ``std = 0`` it is 0, as
    autograd's ``std`` backward gives.
    """
    n = x_N.shape[0]
    std, mean = torch.std_mean(x_N, dim=0, correction=correction, keepdim=True)
    centred = x_N - mean
    # (β/(N−c)) / std as Tensor.__rtruediv__ computes it (reciprocal, then the product),
    # without its Python wrapper.
    scale = torch.mul(torch.reciprocal(std), beta / (n - correction)).masked_fill(std == 0, 0.0)
    return centred * scale + 1.0 / n


def _into_slots(grad_tail: Tensor, q_NBM: Tensor, tail: str, zero: float = 0.0) -> Tensor:
    """``grad_tail`` (over the slots of :func:`_slots`) placed into zeros shaped like ``q``
    (``zero``: ``0.0``, or ``-0.0`` for a negated gradient, the bits of ``−0.0``)."""
    pad = q_NBM.shape[-1] - grad_tail.shape[-1]
    if pad == 0:
        return grad_tail
    return torch.nn.functional.pad(
        grad_tail, (pad, 0) if tail == "upper" else (0, pad), value=zero
    )


def reward_upper_bound_grad(
    q_NBM: Tensor,
    beta: float,
    *,
    correction: int = 0,
    spread: str = "critic_means",
    fraction: float = 1.0,
) -> Tensor:
    """``∂ Q_r^UB / ∂q``, shaped like ``q_NBM``: the gradient of :func:`reward_upper_bound`.

    Written out so that exploration needs no autograd pass: with ``m_n`` the critic means over
    the ``k`` slots, ``spread="critic_means"`` gives ``(1/N + β (m_n − m̄)/((N−c) std)) / k``
    on the slots; ``"per_slot"`` the same per slot, over ``k``. Slots outside get 0.

    Examples:
        >>> import torch
        >>> q = torch.tensor([[[1.0, 3.0]], [[3.0, 5.0]]])  # critic means 2 and 4, std 1
        >>> reward_upper_bound_grad(q, beta=4.0)  # (1/2 ∓ 4·1/(2·1)) / 2
        tensor([[[-0.7500, -0.7500]],
        <BLANKLINE>
                [[ 1.2500,  1.2500]]])
    """
    tail_NBK = _slots(q_NBM, fraction)
    k = tail_NBK.shape[-1]
    if spread == "critic_means":
        per_critic = _spread_grad(tail_NBK.mean(dim=-1), beta, correction) / k
        return _into_slots(per_critic.unsqueeze(-1).expand_as(tail_NBK), q_NBM, "upper")
    if spread == "per_slot":
        return _into_slots(_spread_grad(tail_NBK, beta, correction) / k, q_NBM, "upper")
    raise ValueError(f"spread must be 'critic_means' or 'per_slot', got {spread!r}.")


def cost_lower_bound_grad(
    q_NBM: Tensor, fraction: float, beta: float, *, correction: int = 0, tail: str = "upper"
) -> Tensor:
    """``∂ Q_c^LB / ∂q``, shaped like ``q_NBM``: the gradient of :func:`cost_lower_bound`.

    On the ``T`` chosen slots ``(1/N − β (q_nt − q̄_t)/((N−c) std_t)) / T``, 0 elsewhere.

    Examples:
        >>> import torch
        >>> q = torch.tensor([[[0.0, 2.0]], [[0.0, 4.0]]])  # tail slot 1: values 2 and 4
        >>> cost_lower_bound_grad(q, 0.5, beta=3.0)  # slot 1: 1/2 ± 3·1/(2·1)
        tensor([[[ 0.,  2.]],
        <BLANKLINE>
                [[ 0., -1.]]])
    """
    tail_NBT = _slots(q_NBM, fraction, tail)
    grad = _spread_grad(tail_NBT, -beta, correction) / tail_NBT.shape[-1]
    return _into_slots(grad, q_NBM, tail)


def bound_cotangents(
    q_r: Tensor,
    q_c: Tensor,
    beta_r: float,
    beta_c: float,
    *,
    correction: int,
    spread: str,
    reward_fraction: float,
    cost_fraction: float,
    cost_tail: str,
    constants: dict,
) -> tuple[Tensor, Tensor]:
    """``(∂Q_r^UB/∂q_r, −∂Q_c^LB/∂q_c)``, bit for bit :func:`reward_upper_bound_grad` and the
    negated :func:`cost_lower_bound_grad`, in one pass of the spread gradient.

    Both are :func:`_spread_grad` along the critic dim, per column: the reward's critic means
    (or slots) and the cost's chosen slots are set side by side and go through one
    ``std_mean`` and one chain of elementwise operations, with the per-column factors
    (``β_r/(N−c)``, ``k`` on the reward's columns; ``−β_c/(N−c)``, ``−T`` on the cost's)
    as tensors. Each column's numbers are those of the separate calls: the reductions run
    along dim 0 column by column, and a product or quotient with a float32 tensor holding a
    factor is the one with that factor as a scalar. ``constants`` caches the factor tensors
    per dtype, device and width (the caller keeps it).
    """
    r_tail = _slots(q_r, reward_fraction)
    c_tail = _slots(q_c, cost_fraction, cost_tail)
    if spread == "critic_means":
        r_cols = r_tail.mean(dim=-1, keepdim=True)
    elif spread == "per_slot":
        r_cols = r_tail
    else:
        raise ValueError(f"spread must be 'critic_means' or 'per_slot', got {spread!r}.")
    n, kr, t = q_r.shape[0], r_cols.shape[-1], c_tail.shape[-1]
    key = (q_r.dtype, q_r.device, n, kr, t)
    factors = constants.get(key)
    if factors is None:
        k = r_tail.shape[-1]
        factor = [beta_r / (n - correction)] * kr + [-beta_c / (n - correction)] * t
        divisor = [float(k)] * kr + [float(-t)] * t
        factors = constants[key] = (
            torch.tensor(factor, dtype=q_r.dtype, device=q_r.device),
            torch.tensor(divisor, dtype=q_r.dtype, device=q_r.device),
        )
    x = torch.cat([r_cols, c_tail], dim=-1)
    std, mean = torch.std_mean(x, dim=0, correction=correction, keepdim=True)
    centred = x - mean
    scale = torch.mul(torch.reciprocal(std), factors[0]).masked_fill(std == 0, 0.0)
    grad = (centred * scale + 1.0 / n) / factors[1]
    ct_r = grad[..., :kr]
    if spread == "critic_means":
        ct_r = ct_r.expand_as(r_tail)
    return (
        _into_slots(ct_r, q_r, "upper"),
        _into_slots(grad[..., kr:], q_c, cost_tail, -0.0),
    )


def cost_mean_grad(q_NBM: Tensor) -> Tensor:
    """``∂ Q_c^mean / ∂q = 1/(N·M)`` everywhere, shaped like ``q_NBM``."""
    return q_NBM.new_full(q_NBM.shape, 1.0 / (q_NBM.shape[0] * q_NBM.shape[-1]))
