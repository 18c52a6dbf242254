"""Distributional-critic math shared by the losses: pooled truncated targets, quantile Huber.

Shape suffixes: ``N`` critics, ``B`` batch (any number of dims), ``M`` quantiles per critic,
``K`` target atoms.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "quantile_midpoints",
    "truncated_pooled_atoms",
    "quantile_huber_loss",
    "quantile_huber_loss_pairwise",
]


def quantile_midpoints(num_quantiles: int, *, device=None, dtype=None) -> Tensor:
    """The quantile fractions ``τ_i = (i + 0.5) / M`` the critic's outputs stand for."""
    if num_quantiles < 1:
        raise ValueError(f"num_quantiles must be >= 1, got {num_quantiles}.")
    return (torch.arange(num_quantiles, device=device, dtype=dtype) + 0.5) / num_quantiles


def truncated_pooled_atoms(
    quantiles_NBM: Tensor, drop: int, side: Literal["top", "bottom"]
) -> Tensor:
    """Pool the atoms of all critics, sort them, and drop ``drop`` of them from one side.

    TQC's target (Kuznetsov et al., 2020, Eq. 10): pooling before trimming removes the
    ensemble's overestimated atoms. Reward targets drop the ``top`` atoms; cost targets drop the
    ``bottom`` ones, so the cost is not under-estimated (docs/ALGORITHM.md, "Critics").

    Args:
        quantiles_NBM: critic outputs, critics first, quantiles last.
        drop: how many pooled atoms to discard (``k · N`` for ``k`` per critic).
        side: ``"top"`` or ``"bottom"``.

    Returns:
        the remaining atoms, sorted ascending, shape ``(*B, N·M − drop)``.

    Examples:
        >>> q = torch.tensor([[[0.0, 4.0]], [[1.0, 3.0]]])  # N=2, B=1, M=2
        >>> truncated_pooled_atoms(q, 1, "top")
        tensor([[0., 1., 3.]])
        >>> truncated_pooled_atoms(q, 1, "bottom")
        tensor([[1., 3., 4.]])
    """
    if side not in ("top", "bottom"):
        raise ValueError(f"side must be 'top' or 'bottom', got {side!r}.")
    n, m = quantiles_NBM.shape[0], quantiles_NBM.shape[-1]
    if not 0 <= drop < n * m:
        raise ValueError(
            f"drop={drop} must be in [0, {n * m - 1}]: the {n} critics x {m} quantiles give "
            f"{n * m} pooled atoms and at least one must remain."
        )
    pooled_BK = quantiles_NBM.movedim(0, -2).flatten(-2)
    sorted_BK = pooled_BK.sort(dim=-1).values
    if side == "top":
        return sorted_BK[..., : n * m - drop]
    return sorted_BK[..., drop:]


def quantile_huber_loss_pairwise(pred_NBM: Tensor, target_BK: Tensor, kappa: float = 1.0) -> Tensor:
    """Reference quantile Huber loss, one term per (prediction, target atom) pair.

    Same value as :func:`quantile_huber_loss`; it materialises the ``N·B·M·K`` pairwise tensor,
    so it is kept for tests and as the readable definition.
    """
    tau_M = quantile_midpoints(pred_NBM.shape[-1], device=pred_NBM.device, dtype=pred_NBM.dtype)
    delta = target_BK.detach().unsqueeze(0).unsqueeze(-2) - pred_NBM.unsqueeze(-1)  # N,B,M,K
    abs_delta = delta.abs()
    huber = torch.where(abs_delta <= kappa, 0.5 * delta**2, kappa * (abs_delta - 0.5 * kappa))
    weight = (tau_M.unsqueeze(-1) - (delta.detach() < 0).to(delta.dtype)).abs()
    return (weight * huber).mean(dim=(-1, -2))


def quantile_huber_loss(
    pred_NBM: Tensor, target_BK: Tensor, kappa: float = 1.0, *, targets_sorted: bool = False
) -> Tensor:
    r"""Quantile Huber loss of every predicted quantile against every target atom.

    For critic ``n`` at one sample, with predictions ``p_i`` (fractions ``τ_i = (i+0.5)/M``)
    and target atoms ``t_k``::

        loss_n = 1/(M·K) Σ_i Σ_k |τ_i − 1{t_k − p_i < 0}| · huber_κ(t_k − p_i)
        huber_κ(x) = x²/2 if |x| ≤ κ else κ(|x| − κ/2)

    (Dabney et al., 2018, Eq. 10, without the 1/κ; TQC's critic loss). The targets are treated
    as constants (no gradient).

    Why not the pairwise tensor: it has ``N·B·M·K`` entries (3.7 M at the reference size), and
    each elementwise pass over it costs more than the critics' matrix multiplies. Here the
    targets of each sample are sorted once, and for each prediction the atoms fall into four
    ranges: ``t < p−κ`` (linear, weight 1−τ), ``p−κ ≤ t < p`` (quadratic, 1−τ), ``p ≤ t ≤ p+κ``
    (quadratic, τ) and ``t > p+κ`` (linear, τ). Each range's sum of Huber terms is a closed
    form of its count, ``Σ t`` and ``Σ t²``, read from prefix sums at ``searchsorted``
    positions, so the cost is ``O(N·B·M·log K)`` and autograd differentiates the closed form
    exactly. The prefix sums are taken in float64 around each sample's mean atom, so the
    quadratic terms do not lose precision to cancellation; the result has the input's dtype.

    Args:
        pred_NBM: predicted quantiles, critics first, quantiles last (``N, *B, M``).
        target_BK: target atoms per sample (``*B, K``).
        kappa: Huber threshold κ > 0.
        targets_sorted: promise that ``target_BK`` is sorted ascending along its last dim
            (true for :func:`truncated_pooled_atoms`); otherwise it is sorted here.

    Returns:
        the loss per critic and sample, shape ``(N, *B)``.

    Examples:
        >>> pred = torch.tensor([[[0.0, 1.0]]], requires_grad=True)  # N=1, B=1, M=2
        >>> target = torch.tensor([[0.5]])
        >>> loss = quantile_huber_loss(pred, target)
        >>> loss  # τ = (0.25, 0.75): (0.25 · huber(0.5) + (1 − 0.75) · huber(−0.5)) / 2
        tensor([[0.0312]], grad_fn=<ToCopyBackward0>)
        >>> torch.allclose(loss, quantile_huber_loss_pairwise(pred, target))
        True
    """
    if not kappa > 0:
        raise ValueError(f"kappa must be > 0, got {kappa!r}.")
    n, m, k = pred_NBM.shape[0], pred_NBM.shape[-1], target_BK.shape[-1]
    batch = pred_NBM.shape[1:-1]
    if target_BK.shape[:-1] != batch:
        raise ValueError(
            f"target batch shape {tuple(target_BK.shape[:-1])} does not match the predictions' "
            f"{tuple(batch)} (pred shape {tuple(pred_NBM.shape)}, target shape "
            f"{tuple(target_BK.shape)})."
        )
    b = batch.numel()
    t_BK = target_BK.detach().reshape(b, k).to(torch.float64)
    if not targets_sorted:
        t_BK = t_BK.sort(dim=-1).values
    centre_B1 = t_BK.mean(dim=-1, keepdim=True)
    t_BK = (t_BK - centre_B1).contiguous()
    zeros = t_BK.new_zeros(b, 1)
    sum1 = torch.cat([zeros, t_BK.cumsum(-1)], dim=-1)  # sum1[:, j] = Σ_{k<j} t_k
    sum2 = torch.cat([zeros, (t_BK**2).cumsum(-1)], dim=-1)

    # predictions as (B, N·M) rows so that searchsorted pairs each row with its sample's atoms
    p_BP = (pred_NBM.reshape(n, b, m).to(torch.float64) - centre_B1).permute(1, 0, 2)
    p_BP = p_BP.reshape(b, n * m)
    p_detached = p_BP.detach().contiguous()
    lo = torch.searchsorted(t_BK, p_detached - kappa)  # #{t < p − κ}
    mid = torch.searchsorted(t_BK, p_detached)  # #{t < p}
    hi = torch.searchsorted(t_BK, p_detached + kappa, right=True)  # #{t ≤ p + κ}

    def range_stats(start: Tensor, stop: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Count, Σ t and Σ t² of the atoms at sorted positions [start, stop)."""
        return (
            (stop - start).to(torch.float64),
            sum1.gather(1, stop) - sum1.gather(1, start),
            sum2.gather(1, stop) - sum2.gather(1, start),
        )

    n_a, s_a, _ = range_stats(torch.zeros_like(lo), lo)
    n_b, s_b, q_b = range_stats(lo, mid)
    n_c, s_c, q_c = range_stats(mid, hi)
    n_d, s_d, _ = range_stats(hi, torch.full_like(hi, k))
    p = p_BP
    below = kappa * (n_a * p - s_a) - 0.5 * kappa**2 * n_a + 0.5 * (q_b - 2 * p * s_b + n_b * p**2)
    above = 0.5 * (q_c - 2 * p * s_c + n_c * p**2) + kappa * (s_d - n_d * p) - 0.5 * kappa**2 * n_d

    tau_P = quantile_midpoints(m, device=p.device, dtype=torch.float64).repeat(n)
    loss_BP = ((1 - tau_P) * below + tau_P * above) / k
    loss_NB = loss_BP.reshape(b, n, m).mean(-1).transpose(0, 1)
    return loss_NB.reshape(n, *batch).to(pred_NBM.dtype)
