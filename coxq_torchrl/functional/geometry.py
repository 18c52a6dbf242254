r"""Σ-metric geometry of the COX exploration shift (docs/ALGORITHM.md, "Exploration").

The exploration policy is the target policy's Gaussian over the pre-tanh action,
``N(μ_T, Σ_T)`` with ``Σ_T = diag(σ²)``, whose mean is shifted: ``μ_E = μ_T + Δ``. Everything
here works in the metric that this Gaussian induces.

* **Why Σ.** ``KL(N(μ, Σ) ‖ N(μ + Δ, Σ)) = ½ Δᵀ Σ⁻¹ Δ``, so a Mahalanobis radius ``δ`` on the
  shift, ``‖Δ‖_{Σ⁻¹} ≤ δ``, is exactly a KL budget of ``δ²/2``.
* **Natural-gradient step.** Maximising a linear objective ``⟨v, Δ⟩`` under that budget gives
  ``Δ = δ Σ v / ‖v‖_Σ``: the step is ``η Σ v`` with ``η ≤ η_KL = δ / ‖v‖_Σ``, and its
  Mahalanobis length is ``‖η Σ v‖_{Σ⁻¹} = η ‖v‖_Σ``. Here ``⟨x, y⟩_Σ = Σ_i x_i σ_i² y_i`` and
  ``‖x‖_Σ = sqrt(⟨x, x⟩_Σ)`` (:func:`sigma_inner`, :func:`sigma_norm`).
* **First order.** Along the step ``Δ = η Σ u`` a critic with gradient ``g`` (w.r.t. ``μ``)
  changes by ``⟨g, Δ⟩ = η ⟨g, u⟩_Σ``. So "the reward bound does not decrease and the cost
  bound does not increase" (``g_r = ∇Q_r^UB``, ``g_c = −∇Q_c^LB``) is the cone
  ``K = {u : ⟨g_r, u⟩_Σ ≥ 0, ⟨g_c, u⟩_Σ ≥ 0}``, and the closest admissible direction is the
  Σ-metric projection onto ``K`` (:func:`policy_mgda`, COX-Q Lemma 1); note
  ``‖u − v‖_Σ = ‖Σu − Σv‖_{Σ⁻¹}``: it is the Mahalanobis distance between the two steps.
* **Step size.** :func:`adaptive_step` (COX-Q Lemma 2) picks ``η ∈ [0, η_KL]`` so that the
  first-order cost increase ``η ⟨g_m, v⟩_Σ`` stays within the slack ``d − Q_c^CVaR``, and
  :func:`shift_loc` applies ``μ_E = μ_T + η Σ v``.

All functions are batched over the last dimension (the action dimension); leading dimensions
broadcast, and per-sample scalars are given without the action dimension (shape ``(...)``).
They are pure torch, work in float32 and float64, never produce NaN/inf for zero gradients or
zero directions, and stay differentiable (they are usually called under ``torch.no_grad()``).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = [
    "adaptive_step",
    "lemma2_step_and_norm",
    "policy_mgda",
    "project_to_cone",
    "shift_loc",
    "sigma_inner",
    "sigma_norm",
]


def _check_last_dims(**tensors: Tensor) -> None:
    """Raise ``ValueError`` unless all tensors have at least one dim and equal last dims."""
    shapes = {name: tuple(t.shape) for name, t in tensors.items()}
    if any(len(s) == 0 for s in shapes.values()) or len({s[-1] for s in shapes.values()}) > 1:
        described = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
        raise ValueError(f"Mismatched last (action) dimensions: {described}.")


def _as_tensor(x: Tensor | float, like: Tensor) -> Tensor:
    return torch.as_tensor(x, dtype=like.dtype, device=like.device)


def sigma_inner(x: Tensor, y: Tensor, var: Tensor) -> Tensor:
    """Σ inner product ``⟨x, y⟩_Σ = Σ_i x_i var_i y_i`` over the last dim, shape ``(...)``.

    Examples:
        >>> import torch
        >>> x, y, var = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 4.0]), torch.tensor([1.0, 0.5])
        >>> sigma_inner(x, y, var)  # 1·1·3 + 2·0.5·4
        tensor(7.)
    """
    _check_last_dims(x=x, y=y, var=var)
    return (x * var * y).sum(-1)


def sigma_norm(x: Tensor, var: Tensor) -> Tensor:
    """Σ norm ``‖x‖_Σ = sqrt(⟨x, x⟩_Σ)`` over the last dim, shape ``(...)``.

    The gradient at ``x = 0`` is 0 (not NaN).

    Examples:
        >>> import torch
        >>> sigma_norm(torch.tensor([3.0, 4.0]), torch.tensor([1.0, 1.0]))
        tensor(5.)
        >>> sigma_norm(torch.tensor([1.0, 1.0]), torch.tensor([9.0, 16.0]))
        tensor(5.)
    """
    sq = sigma_inner(x, x, var)
    if not (torch.is_grad_enabled() and (x.requires_grad or var.requires_grad)):
        # Same values (sqrt(0) = 0); the guard below only keeps the gradient at 0 finite.
        return sq.sqrt()
    pos = sq > 0
    root = torch.sqrt(torch.where(pos, sq, torch.ones_like(sq)))
    return torch.where(pos, root, torch.zeros_like(sq))


def _sigma_unit(g: Tensor, var: Tensor) -> Tensor:
    """``g / ‖g‖_Σ`` (0 where ``g`` is 0), pre-scaled by ``max |g|`` against under/overflow."""
    m = g.abs().amax(-1, keepdim=True)
    gs = g / torch.where(m > 0, m, torch.ones_like(m))
    sq = sigma_inner(gs, gs, var).unsqueeze(-1)
    pos = sq > 0
    norm = torch.sqrt(torch.where(pos, sq, torch.ones_like(sq)))
    return torch.where(pos, gs / norm, torch.zeros_like(gs))


def project_to_cone(v: Tensor, g_r: Tensor, g_c: Tensor, var: Tensor) -> tuple[Tensor, Tensor]:
    """Σ-metric projection of an arbitrary ``v`` onto ``K = {u : ⟨g_r,u⟩_Σ ≥ 0, ⟨g_c,u⟩_Σ ≥ 0}``.

    Solves ``argmin_u ‖u − v‖²_Σ`` s.t. both constraints (the general form behind COX-Q
    Lemma 1, see :func:`policy_mgda`) exactly, by the KKT conditions of this 2-constraint QP.
    With the Σ-unit normals ``a = g_r/‖g_r‖_Σ``, ``b = g_c/‖g_c‖_Σ`` (0 for a zero gradient,
    whose constraint always holds), ``p = ⟨v,a⟩_Σ``, ``q = ⟨v,b⟩_Σ``, ``c = ⟨a,b⟩_Σ``, and
    ``u = v + α a + β b`` with multipliers ``α, β ≥ 0``:

    1. no constraint active (``v ∈ K``): ``p ≥ 0`` and ``q ≥ 0`` → ``u = v``;
    2. only ``g_r`` active: ``α = −p > 0`` and ``⟨b, v − p a⟩_Σ = q − p c ≥ 0`` → ``u = v − p a``;
    3. only ``g_c`` active: ``β = −q > 0`` and ``p − q c ≥ 0`` → ``u = v − q b``;
    4. otherwise both are active: ``u`` is the Σ-orthogonal projection of ``v`` onto the
       intersection of both planes, computed by Gram–Schmidt (``b' = b − c a``, twice), which
       stays finite when ``g_r ∥ g_c`` (then ``b'`` vanishes and the intersection is one plane).

    For (anti)parallel or zero gradients one of cases 1–3 always holds in exact arithmetic, so
    case 4 is reached only when the two planes really intersect in a smaller subspace.

    Returns ``(u, changed)``; ``changed`` (bool, ``(...)``) is ``True`` where ``v ∉ K``.

    Examples:
        >>> import torch
        >>> one = torch.ones(3)
        >>> u, changed = project_to_cone(  # v is below both planes: the answer is their line
        ...     torch.tensor([-1.0, -1.0, 2.0]), torch.eye(3)[0], torch.eye(3)[1], one)
        >>> u, changed
        (tensor([0., 0., 2.]), tensor(True))
    """
    _check_last_dims(v=v, g_r=g_r, g_c=g_c, var=var)
    v, g_r, g_c, var = torch.broadcast_tensors(v, g_r, g_c, var)
    a = _sigma_unit(g_r, var)
    b = _sigma_unit(g_c, var)
    p = sigma_inner(v, a, var)
    q = sigma_inner(v, b, var)
    c = sigma_inner(a, b, var)

    keep = (p >= 0) & (q >= 0)
    only_r = (p < 0) & (q - p * c >= 0)
    only_c = (q < 0) & (p - q * c >= 0)

    u_r = v - p.unsqueeze(-1) * a
    u_c = v - q.unsqueeze(-1) * b

    # Both planes: remove v's components along a and along b' ⟂_Σ a (Gram–Schmidt, twice).
    b_perp = b - c.unsqueeze(-1) * a
    b_perp = b_perp - sigma_inner(b_perp, a, var).unsqueeze(-1) * a
    sq = sigma_inner(b_perp, b_perp, var)
    eps = torch.finfo(v.dtype).eps
    independent = sq > (64.0 * eps) ** 2  # below: numerically parallel, one plane
    coef = sigma_inner(v, b_perp, var) / torch.where(independent, sq, torch.ones_like(sq))
    coef = torch.where(independent, coef, torch.zeros_like(coef))
    u_both = u_r - coef.unsqueeze(-1) * b_perp

    u = torch.where(
        keep.unsqueeze(-1),
        v,
        torch.where(
            only_r.unsqueeze(-1),
            u_r,
            torch.where(only_c.unsqueeze(-1), u_c, u_both),
        ),
    )
    return u, ~keep


def policy_mgda(
    g_r: Tensor, g_c: Tensor, lam: Tensor | float, var: Tensor
) -> tuple[Tensor, Tensor]:
    """Policy-MGDA direction (COX-Q Lemma 1): ``v = g_r + lam·g_c`` projected onto the cone.

    ``u = argmin_u ‖u − v‖²_Σ`` s.t. ``⟨g_r, u⟩_Σ ≥ 0`` and ``⟨g_c, u⟩_Σ ≥ 0``, so the step
    ``Σ u`` does not decrease the reward bound nor increase the cost bound to first order
    (with ``g_c = −∇Q_c^LB``). For ``lam ≥ 0`` this is docs/ALGORITHM.md's rule (project onto the
    ``g_r`` plane if ``⟨v,g_r⟩_Σ < 0``, else onto the ``g_c`` plane if ``⟨v,g_c⟩_Σ < 0``, else
    keep ``v``); for any ``lam`` and gradients the exact KKT solution of
    :func:`project_to_cone` is used. ``lam`` has shape ``(...)`` (or is a scalar).

    Returns ``(u, changed)``, ``changed`` (bool, ``(...)``) where a constraint was active.

    Examples:
        >>> import torch
        >>> g_r, g_c, var = torch.tensor([1.0, 0.0]), torch.tensor([1.0, 1.0]), torch.ones(2)
        >>> policy_mgda(g_r, g_c, 0.5, var)  # v = [1.5, 0.5] is in the cone
        (tensor([1.5000, 0.5000]), tensor(False))
        >>> policy_mgda(g_r, g_c, -2.0, var)  # v = [-1, -2]: onto the g_c plane x + y = 0
        (tensor([ 0.5000, -0.5000]), tensor(True))
    """
    _check_last_dims(g_r=g_r, g_c=g_c, var=var)
    lam = _as_tensor(lam, g_r)
    v = g_r + lam.unsqueeze(-1) * g_c
    return project_to_cone(v, g_r, g_c, var)


def adaptive_step(
    v: Tensor,
    g_m: Tensor,
    var: Tensor,
    slack: Tensor | float,
    delta: Tensor | float,
    *,
    stop_when_rising: bool = False,
) -> Tensor:
    """Adaptive step size (COX-Q Lemma 2), shape ``(...)``.

    ``η_KL = δ / ‖v‖_Σ`` (the KL budget), ``s = ⟨g_m, v⟩_Σ`` (first-order cost increase per
    unit ``η``), ``r = slack = d − Q_c^CVaR``:
    ``η = η_KL`` if ``s ≤ 0``; ``min(η_KL, r/s)`` if ``s > 0`` and ``r > 0``; ``0`` if ``s > 0``
    and ``r ≤ 0``. This is the largest minimiser of the hinge ``[η s − r]_+`` on ``[0, η_KL]``.
    A zero direction (``‖v‖_Σ = 0``) gives ``η = 0``. ``slack`` and ``delta ≥ 0`` have shape
    ``(...)`` or are scalars. ``stop_when_rising`` gives ``η = 0`` whenever ``s > 0``, whatever
    the slack (the paper's driving variant).

    Examples:
        >>> import torch
        >>> v, var = torch.tensor([3.0, 4.0]), torch.ones(2)  # ‖v‖_Σ = 5, η_KL = δ/5 = 0.2
        >>> adaptive_step(v, torch.tensor([-1.0, 0.0]), var, 0.3, 1.0)  # s = -3 ≤ 0
        tensor(0.2000)
        >>> adaptive_step(v, torch.tensor([1.0, 0.0]), var, 0.3, 1.0)  # s = 3: r/s = 0.1
        tensor(0.1000)
        >>> adaptive_step(v, torch.tensor([1.0, 0.0]), var, -1.0, 1.0)  # s > 0, r ≤ 0
        tensor(0.)
        >>> adaptive_step(torch.zeros(2), torch.tensor([1.0, 0.0]), var, 0.3, 1.0)
        tensor(0.)
    """
    _check_last_dims(v=v, g_m=g_m, var=var)
    if isinstance(delta, (int, float)) and delta < 0:
        raise ValueError(f"delta must be >= 0, got {delta}.")
    return _adaptive_step_and_norm(v, g_m, var, slack, delta, stop_when_rising)[0]


def _adaptive_step_and_norm(
    v: Tensor,
    g_m: Tensor,
    var: Tensor,
    slack: Tensor | float,
    delta: Tensor | float,
    stop_when_rising: bool = False,
) -> tuple[Tensor, Tensor]:
    """:func:`adaptive_step` (inputs unchecked) and ``‖v‖_Σ``, which callers reuse."""
    r = _as_tensor(slack, v)
    delta = _as_tensor(delta, v)
    norm = sigma_norm(v, var)
    nonzero = norm > 0
    eta_kl = torch.where(nonzero, delta / torch.where(nonzero, norm, torch.ones_like(norm)), 0.0)
    s = sigma_inner(g_m, v, var)
    s, r, eta_kl = torch.broadcast_tensors(s, r, eta_kl)
    rising = s > 0
    ratio = r / torch.where(rising, s, torch.ones_like(s))
    if stop_when_rising:
        return torch.where(rising, torch.zeros_like(eta_kl), eta_kl), norm
    capped = torch.where(r > 0, torch.minimum(eta_kl, ratio), torch.zeros_like(eta_kl))
    return torch.where(rising, capped, eta_kl), norm


def lemma2_step_and_norm(
    v: Tensor, g_m: Tensor, var: Tensor, slack: Tensor, delta: Tensor, stop_when_rising: bool
) -> tuple[Tensor, Tensor]:
    """:func:`adaptive_step` and ``‖v‖_Σ`` on tensors of one shape (no grad), to the bit.

    The same products, sums and divisions in the same order, without the guards' extra
    operations (each value a guard replaces is never selected): what the exploration module
    runs at every collection step, where those operations are a measurable part of the cost.
    Inputs are unchecked: ``slack`` and ``delta`` are tensors shaped like ``v.shape[:-1]``.

    Examples:
        >>> import torch
        >>> v, var = torch.tensor([3.0, 4.0]), torch.ones(2)  # ‖v‖_Σ = 5
        >>> lemma2_step_and_norm(v, torch.tensor([1.0, 0.0]), var, torch.tensor(0.3),
        ...                      torch.tensor(1.0), False)  # s = 3: min(1/5, 0.3/3)
        (tensor(0.1000), tensor(5.))
    """
    norm = (v * var * v).sum(-1).sqrt()  # sigma_norm(v, var)
    nonzero = norm > 0
    eta_kl = torch.where(nonzero, delta / norm, 0.0)
    s = (g_m * var * v).sum(-1)  # sigma_inner(g_m, v, var)
    rising = s > 0
    if stop_when_rising:
        return torch.where(rising, 0.0, eta_kl), norm
    capped = torch.where(slack > 0, torch.minimum(eta_kl, slack / s), 0.0)
    return torch.where(rising, capped, eta_kl), norm


def shift_loc(loc: Tensor, v: Tensor, var: Tensor, eta: Tensor | float) -> Tensor:
    """Exploration mean ``μ_E = μ_T + η · Σ_T v`` (elementwise ``var * v``).

    Its Mahalanobis length is ``‖μ_E − μ_T‖_{Σ⁻¹} = η ‖v‖_Σ``, at most ``δ`` for the ``η`` of
    :func:`adaptive_step` (COX-Q Lemma 2). ``eta`` has shape ``(...)`` or is a scalar.

    Examples:
        >>> import torch
        >>> shift_loc(torch.tensor([1.0, -1.0]), torch.tensor([1.0, 2.0]),
        ...           torch.tensor([4.0, 0.25]), 0.5)
        tensor([ 3.0000, -0.7500])
    """
    _check_last_dims(loc=loc, v=v, var=var)
    eta = _as_tensor(eta, v)
    return loc + eta.unsqueeze(-1) * var * v
