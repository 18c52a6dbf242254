"""Quantile Huber loss and truncated pooled atoms (docs/ALGORITHM.md, "Critics") by hand.

The closed form (:func:`quantile_huber_loss`) is checked three ways: against hand arithmetic on
tiny cases (atoms on both sides of ``p ± κ``, ties at ``p`` and at ``p ± κ``), against the
pairwise reference on random inputs at several scales, κ and dtypes (value and gradient), and
for the contract that targets are constants.

Notation in the comments: ``τ = (i + 0.5)/M``; ``δ = t − p``; ``w = |τ − 1{δ < 0}|``;
``huber_κ(δ) = δ²/2`` if ``|δ| ≤ κ`` else ``κ(|δ| − κ/2)``; ``huber'_κ(δ) = δ`` if ``|δ| ≤ κ``
else ``κ·sign(δ)``; per critic ``loss = Σ_i Σ_k w·huber / (M·K)``, so
``∂loss/∂p_i = −Σ_k w·huber'(δ) / (M·K)``.
"""

import pytest
import torch

from coxq_torchrl.functional.quantile import (
    quantile_huber_loss_pairwise,
    quantile_midpoints,
)
from coxq_torchrl.kernels.quantile import (
    _edge_positions,
    quantile_huber_loss,
    truncated_pooled_atoms,
)
from coxq_torchrl.kernels.sort import argsort_rows

BOTH = [quantile_huber_loss, quantile_huber_loss_pairwise]


def _loss_and_grad(fn, pred, target, kappa, **kwargs):
    pred = pred.clone().requires_grad_(True)
    loss = fn(pred, target, kappa, **kwargs)
    loss.sum().backward()
    return loss.detach(), pred.grad


# ---------------------------------------------------------------- midpoints


def test_quantile_midpoints():
    # τ_i = (i + 0.5) / 4 = 1/8, 3/8, 5/8, 7/8
    torch.testing.assert_close(
        quantile_midpoints(4), torch.tensor([0.125, 0.375, 0.625, 0.875]), rtol=0, atol=0
    )
    assert quantile_midpoints(3, dtype=torch.float64).dtype == torch.float64
    with pytest.raises(ValueError, match="num_quantiles"):
        quantile_midpoints(0)


# ---------------------------------------------------------------- hand cases

# One critic, one sample, M = 2 (τ = 0.25, 0.75), K = 3 atoms, given UNSORTED; p = (0, 1).
HAND_PRED = torch.tensor([[[0.0, 1.0]]])
HAND_TARGET = torch.tensor([[3.5, -2.0, 0.5]])

# κ = 1:
#   p=0 (τ .25): δ = -2 → huber 1·(2 − .5) = 1.5, w .75 → 1.125
#                δ = .5 → .125, w .25 → .03125;  δ = 3.5 → 3.0, w .25 → .75    Σ = 1.90625
#   p=1 (τ .75): δ = -3 → 2.5, w .25 → .625;  δ = -.5 → .125, w .25 → .03125
#                δ = 2.5 → 2.0, w .75 → 1.5                                     Σ = 2.15625
#   loss = (1.90625 + 2.15625) / (2·3) = 4.0625 / 6
#   ∂/∂p0 = −(.75·(−1) + .25·.5 + .25·1)/6 = .375/6;  ∂/∂p1 = −(.25·(−1) + .25·(−.5) + .75·1)/6
#         = −.375/6
# κ = 2 (δ = −2 is now exactly at the edge, quadratic):
#   p=0: δ = -2 → 2.0·.75 = 1.5;  .5 → .125·.25 = .03125;  3.5 → 2(3.5 − 1) = 5·.25 = 1.25
#        Σ = 2.78125
#   p=1: δ = -3 → 2(3 − 1) = 4·.25 = 1;  -.5 → .03125;  2.5 → 2(2.5 − 1) = 3·.75 = 2.25
#        Σ = 3.28125
#   loss = 6.0625 / 6;  ∂/∂p0 = −(.75·(−2) + .25·.5 + .25·2)/6 = .875/6;  ∂/∂p1 = −.875/6
HAND_CASES = [
    (1.0, 4.0625 / 6, [0.375 / 6, -0.375 / 6]),
    (2.0, 6.0625 / 6, [0.875 / 6, -0.875 / 6]),
]


@pytest.mark.parametrize("fn", BOTH)
@pytest.mark.parametrize(("kappa", "value", "grad"), HAND_CASES)
def test_hand_case_beyond_kappa_both_sides(fn, kappa, value, grad):
    loss, g = _loss_and_grad(fn, HAND_PRED, HAND_TARGET, kappa)
    assert loss.shape == (1, 1)
    torch.testing.assert_close(loss, torch.tensor([[value]]), rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(g, torch.tensor([[grad]]), rtol=1e-6, atol=1e-7)


# Ties: targets exactly at a prediction and exactly at p ± κ.
# κ = 1, p = (0, 1), t = (0, 1, 2):
#   p=0 (τ .25): δ = 0, 1, 2 → huber 0, .5, 1.5; all δ ≥ 0 → w .25  Σ = .5
#   p=1 (τ .75): δ = -1 → .5·.25 = .125;  δ = 0 → 0;  δ = 1 → .5·.75 = .375   Σ = .5
#   loss = 1/6;  ∂/∂p0 = −(.25·0 + .25·1 + .25·1)/6 = −.5/6
#   ∂/∂p1 = −(.25·(−1) + .75·0 + .75·1)/6 = −.5/6
# κ = .5, p = (0, 1), t = (−.5, .5, 1.5):
#   p=0: δ = −.5 → .125·.75;  .5 → .125·.25;  1.5 → .5(1.5 − .25) = .625·.25   Σ = .28125
#   p=1: δ = −1.5 → .625·.25;  −.5 → .125·.25;  .5 → .125·.75                  Σ = .28125
#   loss = .5625/6;  ∂/∂p0 = −(.75·(−.5) + .25·.5 + .25·.5)/6 = .125/6;  ∂/∂p1 = −.125/6
TIE_CASES = [
    (1.0, [0.0, 1.0, 2.0], 1.0 / 6, [-0.5 / 6, -0.5 / 6]),
    (0.5, [-0.5, 0.5, 1.5], 0.5625 / 6, [0.125 / 6, -0.125 / 6]),
]


@pytest.mark.parametrize("fn", BOTH)
@pytest.mark.parametrize(("kappa", "target", "value", "grad"), TIE_CASES)
def test_hand_case_ties(fn, kappa, target, value, grad):
    loss, g = _loss_and_grad(fn, HAND_PRED, torch.tensor([target]), kappa)
    torch.testing.assert_close(loss, torch.tensor([[value]]), rtol=1e-6, atol=1e-7)
    torch.testing.assert_close(g, torch.tensor([[grad]]), rtol=1e-6, atol=1e-7)


def test_ties_random_grid_closed_form_matches_pairwise():
    # Predictions and targets on a half-integer grid so many δ are exactly 0 or ±κ.
    gen = torch.Generator().manual_seed(0)
    pred = torch.randint(-6, 7, (2, 5, 4), generator=gen).double() / 2
    target = torch.randint(-6, 7, (5, 9), generator=gen).double() / 2
    for kappa in (0.5, 1.0, 2.0):
        lc, gc = _loss_and_grad(quantile_huber_loss, pred, target, kappa)
        lp, gp = _loss_and_grad(quantile_huber_loss_pairwise, pred, target, kappa)
        torch.testing.assert_close(lc, lp, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(gc, gp, rtol=1e-12, atol=1e-12)


def test_edge_positions_match_a_plain_search_with_ties():
    # The loss searches p − κ, p, p + κ in ascending order and puts the positions back; they
    # must be exactly torch.searchsorted's (left side), ties included (half-integer grid).
    gen = torch.Generator().manual_seed(1)
    target = (torch.randint(-8, 9, (6, 13), generator=gen).double() / 2).sort(-1).values
    pred = torch.randint(-8, 9, (6, 10), generator=gen).double() / 2
    for kappa in (0.5, 1.0):
        got = _edge_positions(target, pred, argsort_rows(pred.float()), kappa)
        want = torch.searchsorted(target, torch.cat([pred - kappa, pred, pred + kappa], 1))
        assert torch.equal(got, want)


# ---------------------------------------------------------------- random agreement


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("kappa", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("scale", [1.0, 10.0, 1000.0])
def test_closed_form_matches_pairwise_random(dtype, kappa, scale):
    gen = torch.Generator().manual_seed(int(scale) + int(10 * kappa))
    n, batch, m, k = 3, (4, 5), 7, 11
    pred = (scale * torch.randn(n, *batch, m, generator=gen, dtype=torch.float64)).to(dtype)
    # Offset the targets so both sides of every prediction are populated, unsorted.
    target = scale * (torch.randn(*batch, k, generator=gen, dtype=torch.float64) + 0.3)
    target = target.to(dtype)
    assert not bool((target.diff(dim=-1) >= 0).all())

    lc, gc = _loss_and_grad(quantile_huber_loss, pred, target, kappa, targets_sorted=False)
    lp, gp = _loss_and_grad(quantile_huber_loss_pairwise, pred, target, kappa)
    assert lc.shape == (n, *batch) and lc.dtype == dtype
    assert gc.dtype == dtype
    if dtype == torch.float64:
        tol = dict(rtol=1e-10, atol=1e-10 * scale)
    else:
        tol = dict(rtol=2e-5, atol=1e-6 * scale)
    torch.testing.assert_close(lc, lp, **tol)
    # the gradient is bounded by κ/M per element, whatever the scale
    torch.testing.assert_close(
        gc, gp, rtol=tol["rtol"], atol=1e-6 if dtype == torch.float32 else 1e-12
    )
    assert gc.abs().max() <= kappa / m + 1e-6


def test_targets_sorted_flag_agrees_with_sorting_here():
    gen = torch.Generator().manual_seed(3)
    pred = torch.randn(2, 6, 5, generator=gen)
    target = torch.randn(6, 8, generator=gen)
    unsorted = quantile_huber_loss(pred, target, 1.0, targets_sorted=False)
    presorted = quantile_huber_loss(pred, target.sort(-1).values, 1.0, targets_sorted=True)
    torch.testing.assert_close(unsorted, presorted, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("fn", BOTH)
def test_targets_are_constants(fn):
    pred = torch.randn(2, 3, 4, requires_grad=True)
    target = torch.randn(3, 5, requires_grad=True)
    fn(pred, target, 1.0).sum().backward()
    assert target.grad is None or torch.count_nonzero(target.grad) == 0
    assert pred.grad is not None and torch.count_nonzero(pred.grad) > 0


def test_loss_is_minimised_by_the_target_quantiles():
    # With K atoms forming a wide uniform grid and κ small, the minimiser of the quantile loss for
    # τ = .25/.75 sits at the .25/.75 empirical quantiles: moving a prediction away increases it.
    target = torch.linspace(-10, 10, 401).unsqueeze(0)
    best = torch.tensor([[[-5.0, 5.0]]])
    base = quantile_huber_loss(best, target, 0.01)
    for shift in (-0.5, 0.5):
        for i in range(2):
            moved = best.clone()
            moved[..., i] += shift
            assert quantile_huber_loss(moved, target, 0.01) > base


def test_quantile_huber_errors():
    pred = torch.zeros(2, 3, 4)
    with pytest.raises(ValueError, match="kappa"):
        quantile_huber_loss(pred, torch.zeros(3, 5), 0.0)
    with pytest.raises(ValueError, match=r"\(4,\).*\(3,\)"):
        quantile_huber_loss(pred, torch.zeros(4, 5))


# ---------------------------------------------------------------- truncated pooled atoms

# N = 2 critics, B = 2 samples, M = 3 quantiles (deliberately unsorted within a critic).
#   sample 0: critic0 (3, 1, 2), critic1 (6, 4, 5) → pooled sorted (1, 2, 3, 4, 5, 6)
#   sample 1: critic0 (0, 0, 9), critic1 (−1, 8, 7) → pooled sorted (−1, 0, 0, 7, 8, 9)
POOL_Q = torch.tensor(
    [
        [[3.0, 1.0, 2.0], [0.0, 0.0, 9.0]],
        [[6.0, 4.0, 5.0], [-1.0, 8.0, 7.0]],
    ]
)


@pytest.mark.parametrize(
    ("drop", "side", "expected"),
    [
        (0, "top", [[1, 2, 3, 4, 5, 6], [-1, 0, 0, 7, 8, 9]]),
        (0, "bottom", [[1, 2, 3, 4, 5, 6], [-1, 0, 0, 7, 8, 9]]),
        (2, "top", [[1, 2, 3, 4], [-1, 0, 0, 7]]),  # the two largest go
        (2, "bottom", [[3, 4, 5, 6], [0, 7, 8, 9]]),  # the two smallest go
        (5, "top", [[1], [-1]]),
        (5, "bottom", [[6], [9]]),
    ],
)
def test_truncated_pooled_atoms_hand(drop, side, expected):
    out = truncated_pooled_atoms(POOL_Q, drop, side)
    torch.testing.assert_close(out, torch.tensor(expected, dtype=torch.float32), rtol=0, atol=0)


def test_truncated_pooled_atoms_multi_dim_batch():
    q = torch.randn(3, 2, 4, 5)  # N=3, B=(2, 4), M=5
    out = truncated_pooled_atoms(q, 4, "bottom")
    assert out.shape == (2, 4, 11)
    # sample (1, 2): its 15 atoms sorted, minus the 4 smallest
    pooled = q[:, 1, 2, :].flatten().sort().values
    torch.testing.assert_close(out[1, 2], pooled[4:], rtol=0, atol=0)


@pytest.mark.parametrize("drop", [6, 7, -1])
def test_truncated_pooled_atoms_bad_drop(drop):
    with pytest.raises(ValueError, match="drop"):
        truncated_pooled_atoms(POOL_Q, drop, "top")


def test_truncated_pooled_atoms_bad_side():
    with pytest.raises(ValueError, match="side"):
        truncated_pooled_atoms(POOL_Q, 1, "middle")
