"""Distributional-critic math shared by the losses: quantile fractions, pooled truncated
targets and the quantile Huber loss, in plain torch (autograd differentiates them).

Shape suffixes: ``N`` critics, ``B`` batch (any number of dims), ``M`` quantiles per critic,
``K`` target atoms. :mod:`coxq_torchrl.kernels` has faster equivalents of the last two (a
NumPy sort, a closed-form loss with its gradient) that the losses use by default.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import torch
from torch import Tensor

__all__ = [
    "check_quantile_huber_inputs",
    "quantile_huber_loss_pairwise",
    "quantile_midpoints",
    "truncated_pooled_atoms",
]


def quantile_midpoints(num_quantiles: int, *, device=None, dtype=None) -> Tensor:
    """The quantile fractions ``τ_i = (i + 0.5) / M`` the critic's outputs stand for.

    Examples:
        >>> quantile_midpoints(4)
        tensor([0.1250, 0.3750, 0.6250, 0.8750])
    """
    if num_quantiles < 1:
        raise ValueError(f"num_quantiles must be >= 1, got {num_quantiles}.")
    return (torch.arange(num_quantiles, device=device, dtype=dtype) + 0.5) / num_quantiles


def _torch_sort_last(x: Tensor) -> Tensor:
    return x.sort(dim=-1).values


def truncated_pooled_atoms(
    quantiles_NBM: Tensor,
    drop: int,
    side: Literal["top", "bottom"],
    *,
    sort: Callable[[Tensor], Tensor] | None = None,
) -> Tensor:
    """Pool the atoms of all critics, sort them, and drop ``drop`` of them from one side.

    TQC's target (Kuznetsov et al., 2020, Eq. 10): pooling before trimming removes the
    ensemble's overestimated atoms. Reward targets drop the ``top`` atoms; cost targets drop the
    ``bottom`` ones, so the cost is not under-estimated (docs/ALGORITHM.md, "Critics").

    Args:
        quantiles_NBM: critic outputs, critics first, quantiles last.
        drop: how many pooled atoms to discard (``k · N`` for ``k`` per critic).
        side: ``"top"`` or ``"bottom"``.

    Keyword Args:
        sort: sorts a tensor ascending along its last dim (values only); default
            ``torch.sort``. A sort's values are unique, so any correct sort gives the same
            atoms (:func:`coxq_torchrl.kernels.sorted_last` is a faster one on the CPU).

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
    sorted_BK = (_torch_sort_last if sort is None else sort)(pooled_BK)
    if side == "top":
        return sorted_BK[..., : n * m - drop]
    return sorted_BK[..., drop:]


def check_quantile_huber_inputs(pred_NBM: Tensor, target_BK: Tensor, kappa: float) -> None:
    """The checks every quantile Huber loss runs first: ``κ > 0`` and matching batch shapes."""
    if not kappa > 0:
        raise ValueError(f"kappa must be > 0, got {kappa!r}.")
    batch = pred_NBM.shape[1:-1]
    if target_BK.shape[:-1] != batch:
        raise ValueError(
            f"target batch shape {tuple(target_BK.shape[:-1])} does not match the predictions' "
            f"{tuple(batch)} (pred shape {tuple(pred_NBM.shape)}, target shape "
            f"{tuple(target_BK.shape)})."
        )


def quantile_huber_loss_pairwise(pred_NBM: Tensor, target_BK: Tensor, kappa: float = 1.0) -> Tensor:
    r"""Quantile Huber loss of every predicted quantile against every target atom, per pair.

    For critic ``n`` at one sample, with predictions ``p_i`` (fractions ``τ_i = (i+0.5)/M``)
    and target atoms ``t_k``::

        loss_n = 1/(M·K) Σ_i Σ_k |τ_i − 1{t_k − p_i < 0}| · huber_κ(t_k − p_i)
        huber_κ(x) = x²/2 if |x| ≤ κ else κ(|x| − κ/2)

    (Dabney et al., 2018, Eq. 10, without the 1/κ; TQC's critic loss). The targets are treated
    as constants (no gradient). This is the readable definition, differentiated by autograd:
    it materialises the ``N·B·M·K`` pairwise tensor.
    :func:`coxq_torchrl.kernels.quantile_huber_loss` computes the same loss in closed form.

    Args:
        pred_NBM: predicted quantiles, critics first, quantiles last (``N, *B, M``).
        target_BK: target atoms per sample (``*B, K``).
        kappa: Huber threshold κ > 0.

    Returns:
        the loss per critic and sample, shape ``(N, *B)``.

    Examples:
        >>> pred = torch.tensor([[[0.0, 1.0]]])  # N=1, B=1, M=2
        >>> # τ = (0.25, 0.75): (0.25 · huber(0.5) + (1 − 0.75) · huber(−0.5)) / 2
        >>> quantile_huber_loss_pairwise(pred, torch.tensor([[0.5]]))
        tensor([[0.0312]])
    """
    check_quantile_huber_inputs(pred_NBM, target_BK, kappa)
    tau_M = quantile_midpoints(pred_NBM.shape[-1], device=pred_NBM.device, dtype=pred_NBM.dtype)
    delta = target_BK.detach().unsqueeze(0).unsqueeze(-2) - pred_NBM.unsqueeze(-1)  # N,B,M,K
    abs_delta = delta.abs()
    huber = torch.where(abs_delta <= kappa, 0.5 * delta**2, kappa * (abs_delta - 0.5 * kappa))
    weight = (tau_M.unsqueeze(-1) - (delta.detach() < 0).to(delta.dtype)).abs()
    return (weight * huber).mean(dim=(-1, -2))
