"""The quantile Huber loss in closed form, and the pooled targets with a fast sort.

:func:`quantile_huber_loss` and :func:`truncated_pooled_atoms` are what the losses call. With
the kernels on (the default, :func:`coxq_torchrl.kernels.enabled`), the loss is the closed form
below, its gradient computed in the same pass, and the atoms are sorted by NumPy on the CPU;
with them off, the plain-torch definitions of :mod:`coxq_torchrl.functional.quantile`, which
autograd differentiates.

Shape suffixes: ``N`` critics, ``B`` batch (any number of dims), ``M`` quantiles per critic,
``K`` target atoms.
"""

from __future__ import annotations

import functools
from typing import Literal

import torch
from torch import Tensor

from coxq_torchrl.functional import quantile as reference
from coxq_torchrl.functional.quantile import check_quantile_huber_inputs, quantile_midpoints
from coxq_torchrl.kernels.sort import argsort_rows, sorted_last
from coxq_torchrl.kernels.switch import enabled

__all__ = ["quantile_huber_loss", "quantile_huber_loss_closed_form", "truncated_pooled_atoms"]


def truncated_pooled_atoms(
    quantiles_NBM: Tensor, drop: int, side: Literal["top", "bottom"]
) -> Tensor:
    """:func:`coxq_torchrl.functional.truncated_pooled_atoms` with NumPy's sort on the CPU
    (:func:`~coxq_torchrl.kernels.sorted_last`; the same atoms); ``torch.sort`` with the
    kernels off (:func:`~coxq_torchrl.kernels.enabled`).

    Examples:
        >>> q = torch.tensor([[[0.0, 4.0]], [[1.0, 3.0]]])  # N=2, B=1, M=2
        >>> truncated_pooled_atoms(q, 1, "top")
        tensor([[0., 1., 3.]])
    """
    sort = sorted_last if enabled() else None
    return reference.truncated_pooled_atoms(quantiles_NBM, drop, side, sort=sort)


def _edge_positions(t_BK: Tensor, p_BP: Tensor, p_order_BP: Tensor, kappa: float) -> Tensor:
    """``searchsorted(t, [p − κ, p, p + κ])`` per row, shape ``(B, 3P)`` (int64).

    The queries are searched in ascending order and the positions put back (same positions:
    the search is exact). A binary search for sorted queries mostly takes its neighbour's
    branches: measured on one thread at B=256, 3·125 queries into 115 atoms, the search is
    about 1.8x faster than for the same queries in random order, and the whole loss (forward
    and backward) about 20 % faster when the predictions spread across the atoms. When they
    do not (untrained critics, all queries on one side of most atoms) the branches are
    predictable anyway and the sort costs about 5 % of the loss.
    """
    b, width = p_BP.shape
    edges = torch.tensor([-kappa, 0.0, kappa], dtype=p_BP.dtype, device=p_BP.device)
    queries = p_BP.gather(1, p_order_BP).unsqueeze(1) + edges.view(1, 3, 1)  # (B, 3, P)
    found = torch.searchsorted(t_BK, queries.view(b, 3 * width)).view(b, 3, width)
    order = p_order_BP.unsqueeze(1).expand(b, 3, width)
    return torch.empty_like(found).scatter_(2, order, found).view(b, 3 * width)


def _edge_coefficients_uncached(m: int, n: int, kappa: float, device) -> tuple[Tensor, ...]:
    tau_P = quantile_midpoints(m, device=device, dtype=torch.float64).repeat(n)
    one_minus_tau = 1 - tau_P
    zero = torch.zeros_like(tau_P)
    half_k2 = 0.5 * kappa * kappa
    a_j = torch.stack([-0.5 * one_minus_tau, 0.5 * (one_minus_tau - tau_P), 0.5 * tau_P])
    c_j = torch.stack([kappa * one_minus_tau, zero, kappa * tau_P])
    e_j = torch.stack([-half_k2 * one_minus_tau, zero, half_k2 * tau_P])
    return kappa * tau_P, a_j, 2 * a_j, c_j, e_j


_edge_coefficients_cached = functools.lru_cache(maxsize=16)(_edge_coefficients_uncached)


def _edge_coefficients(m: int, n: int, kappa: float, device) -> tuple[Tensor, ...]:
    """Per prediction (``P = N·M``, critic-major), the weights of the closed form, float64.

    ``κτ`` (``P``) and, per edge ``lo | mid | hi`` (``3, P``), the weights of ``F_j``
    (``a_j``), of its derivative ``2 G_j`` (``2 a_j``), of ``G_j`` (``c_j``) and of ``n_j``
    (``e_j``). Constants of the loss's shape, so cached (read-only: never modified in place).
    """
    if torch.compiler.is_compiling():
        return _edge_coefficients_uncached(m, n, kappa, device)
    return _edge_coefficients_cached(m, n, kappa, torch.device(device))


class _QuantileHuberClosedForm(torch.autograd.Function):
    """Closed-form loss per prediction and its analytic gradient, in one pass, no graph."""

    @staticmethod
    def forward(ctx, pred_NBM: Tensor, target_BK: Tensor, kappa: float, targets_sorted: bool):
        n, m, k = pred_NBM.shape[0], pred_NBM.shape[-1], target_BK.shape[-1]
        batch = pred_NBM.shape[1:-1]
        b = batch.numel()
        # Targets are constants: sorted, centred and summed once per sample, in float64 so that
        # the prefix sums of squares keep their precision (cheap: B·K numbers).
        t_BK = target_BK.reshape(b, k).to(torch.float64)
        if not targets_sorted:
            t_BK = sorted_last(t_BK)
        centre_B1 = t_BK.mean(dim=-1, keepdim=True)
        t_BK = (t_BK - centre_B1).contiguous()
        zeros = t_BK.new_zeros(b, 1)
        # [Σ_{k<j} t_k for j = 0..K, then Σ_{k<j} t_k² for j = 0..K], side by side.
        sums = torch.cat([zeros, t_BK.cumsum(-1), zeros, (t_BK * t_BK).cumsum(-1)], dim=-1)

        p32 = pred_NBM.detach().reshape(n, b, m).permute(1, 0, 2).reshape(b, n * m)
        p = p32.to(torch.float64) - centre_B1
        # p − c is monotone in p, so the float32 predictions' order sorts the queries.
        # Ties at an edge may fall on either side: the Huber pieces agree there in value and
        # slope, so the result does not change.
        idx = _edge_positions(t_BK, p, argsort_rows(p32), kappa)  # lo | mid | hi
        # Count n_j, Σ t (s_j) and Σ t² (q_j) below each edge j ∈ {lo, mid, hi}, as (B, 3, P).
        # Two gathers, one per half of ``sums``, rather than one through a doubled index: no
        # cat and no index add (the loss with its backward, B=256, 125 predictions, 100-115
        # atoms: 4-9 % faster on one CPU thread, the same numbers).
        s_j = sums[:, : k + 1].gather(1, idx).view(b, 3, n * m)
        q_j = sums[:, k + 1 :].gather(1, idx).view(b, 3, n * m)
        n_j = idx.view(b, 3, n * m).to(torch.float64)
        p3 = p.unsqueeze(1)
        # G_j = Σ_{t<edge j} (p − t) and F_j = Σ_{t<edge j} (t − p)², with F_j' = 2 G_j. The
        # quadratic ranges [lo, mid) and [mid, hi) are differences of F; each linear atom adds
        # κ|t − p| − κ²/2, below the edge lo and from hi to the last atom.
        g_j = torch.mul(n_j, p3).sub_(s_j)
        f_j = (g_j - s_j).mul_(p3).add_(q_j)
        # loss = (1 − τ)·below + τ·above is then Σ_j (a_j F_j + c_j G_j + e_j n_j) plus the part
        # of the range above that reaches to the last atom, τκ(Σt − K p − κK/2).
        kappa_tau_P, a_j, two_a_j, c_j, e_j = _edge_coefficients(m, n, kappa, p.device)
        terms = (f_j * a_j).addcmul_(g_j, c_j).addcmul_(n_j, e_j)
        tail_BP = (sums[:, k : k + 1] - 0.5 * kappa * k).sub(p, alpha=k).mul_(kappa_tau_P)
        loss_BP = terms.sum(1).add_(tail_BP)
        # ∂/∂p of the per-critic mean over M quantiles and K atoms
        grad_BP = (g_j * two_a_j).addcmul_(n_j, c_j).sum(1).sub_(kappa_tau_P, alpha=k)
        grad_BP = grad_BP.div_(k * m)
        loss_NB = loss_BP.reshape(b, n, m).sum(-1).transpose(0, 1) / (k * m)
        out_dtype = pred_NBM.dtype if pred_NBM.dtype in (torch.float32, torch.float64) else (
            torch.float32
        )
        grad_NBM = grad_BP.reshape(b, n, m).transpose(0, 1).to(pred_NBM.dtype)
        ctx.save_for_backward(grad_NBM)
        ctx.pred_shape = pred_NBM.shape
        return loss_NB.reshape(n, *batch).to(out_dtype)

    @staticmethod
    def backward(ctx, grad_out):
        (grad_NBM,) = ctx.saved_tensors
        g = grad_out.reshape(ctx.pred_shape[0], -1, 1).to(grad_NBM.dtype)
        return (grad_NBM * g).reshape(ctx.pred_shape), None, None, None


def quantile_huber_loss_closed_form(
    pred_NBM: Tensor, target_BK: Tensor, kappa: float = 1.0, *, targets_sorted: bool = False
) -> Tensor:
    r"""The quantile Huber loss of
    :func:`~coxq_torchrl.functional.quantile_huber_loss_pairwise`, in closed form.

    Why not the pairwise tensor: it has ``N·B·M·K`` entries (3.7 M at the reference size), and
    each elementwise pass over it costs more than the critics' matrix multiplies. Here the
    targets of each sample are sorted once, and for each prediction the atoms fall into four
    ranges: ``t < p−κ`` (linear, weight 1−τ), ``p−κ ≤ t < p`` (quadratic, 1−τ), ``p ≤ t ≤ p+κ``
    (quadratic, τ) and ``t > p+κ`` (linear, τ). Each range's sum of Huber terms is a closed
    form of its count, ``Σ t`` and ``Σ t²``, read from prefix sums at the positions of one
    ``searchsorted`` of ``p − κ, p, p + κ``, so the cost is ``O(N·B·M·log K)``. The gradient
    is the closed form's derivative, computed in the same pass (a custom autograd function, so
    no graph of the ~30 elementwise steps is kept). The arithmetic is float64 around each
    sample's mean atom, so the quadratic terms do not lose precision to cancellation; the
    result has the input's dtype (float32 for half-precision inputs), the gradient the
    prediction's.

    Args:
        pred_NBM: predicted quantiles, critics first, quantiles last (``N, *B, M``).
        target_BK: target atoms per sample (``*B, K``).
        kappa: Huber threshold κ > 0.
        targets_sorted: promise that ``target_BK`` is sorted ascending along its last dim
            (true for :func:`truncated_pooled_atoms`); otherwise it is sorted here.

    Returns:
        the loss per critic and sample, shape ``(N, *B)``.

    Examples:
        >>> from coxq_torchrl.functional import quantile_huber_loss_pairwise
        >>> pred = torch.tensor([[[0.0, 1.0]]], requires_grad=True)  # N=1, B=1, M=2
        >>> target = torch.tensor([[0.5]])
        >>> loss = quantile_huber_loss_closed_form(pred, target)
        >>> loss.detach()  # τ = (0.25, 0.75): (0.25 · huber(0.5) + (1 − 0.75) · huber(−0.5)) / 2
        tensor([[0.0312]])
        >>> torch.allclose(loss, quantile_huber_loss_pairwise(pred, target))
        True
    """
    check_quantile_huber_inputs(pred_NBM, target_BK, kappa)
    return _QuantileHuberClosedForm.apply(
        pred_NBM, target_BK.detach(), float(kappa), bool(targets_sorted)
    )


def quantile_huber_loss(
    pred_NBM: Tensor, target_BK: Tensor, kappa: float = 1.0, *, targets_sorted: bool = False
) -> Tensor:
    r"""Quantile Huber loss of every predicted quantile against every target atom.

    For critic ``n`` at one sample, with predictions ``p_i`` (fractions ``τ_i = (i+0.5)/M``)
    and target atoms ``t_k``::

        loss_n = 1/(M·K) Σ_i Σ_k |τ_i − 1{t_k − p_i < 0}| · huber_κ(t_k − p_i)
        huber_κ(x) = x²/2 if |x| ≤ κ else κ(|x| − κ/2)

    (Dabney et al., 2018, Eq. 10, without the 1/κ; TQC's critic loss). The targets are treated
    as constants (no gradient). Computed by :func:`quantile_huber_loss_closed_form`, or with
    the kernels off (:func:`~coxq_torchrl.kernels.enabled`) by the pairwise definition
    :func:`~coxq_torchrl.functional.quantile_huber_loss_pairwise` through autograd.

    Args:
        pred_NBM: predicted quantiles, critics first, quantiles last (``N, *B, M``).
        target_BK: target atoms per sample (``*B, K``).
        kappa: Huber threshold κ > 0.
        targets_sorted: promise that ``target_BK`` is sorted ascending along its last dim
            (true for :func:`truncated_pooled_atoms`).

    Returns:
        the loss per critic and sample, shape ``(N, *B)``.

    Examples:
        >>> pred = torch.tensor([[[0.0, 1.0]]])  # N=1, B=1, M=2
        >>> quantile_huber_loss(pred, torch.tensor([[0.5]]))
        tensor([[0.0312]])
    """
    if not enabled():
        return reference.quantile_huber_loss_pairwise(pred_NBM, target_BK, kappa)
    return quantile_huber_loss_closed_form(
        pred_NBM, target_BK, kappa, targets_sorted=targets_sorted
    )
