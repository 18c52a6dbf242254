"""Σ-metric geometry of the COX shift (COX-Q Lemmas 1 and 2) against independent solutions."""

from itertools import combinations

import numpy as np
import pytest
import torch

from coxq_torchrl.modules import (
    adaptive_step,
    policy_mgda,
    project_to_cone,
    shift_loc,
    sigma_inner,
    sigma_norm,
)

# --------------------------------------------------------------------------------------------
# Independent reference for Lemma 1: whiten (w = Σ^{1/2} u) and enumerate active sets.
# --------------------------------------------------------------------------------------------


def _reference_projection(v, g_r, g_c, var):
    """Σ-projection of v onto {⟨g_r,u⟩_Σ ≥ 0, ⟨g_c,u⟩_Σ ≥ 0} in float64 numpy.

    In whitened coordinates the problem is a Euclidean projection onto a polyhedral cone. The
    minimiser is the orthogonal projection of z onto the subspace orthogonal to its active
    normals, so the feasible candidate (over all active sets) closest to z is the answer.
    Returns (u, active set of the chosen candidate).
    """
    s = np.sqrt(var)
    z = s * v
    normals = [s * g for g in (g_r, g_c) if np.any(g != 0)]
    scale = np.linalg.norm(z) + 1e-300
    best, best_dist, best_set = None, np.inf, None
    for k in range(len(normals) + 1):
        for subset in combinations(range(len(normals)), k):
            if subset:
                mat = np.stack([normals[i] for i in subset], axis=1)
                coef = np.linalg.lstsq(mat, z, rcond=None)[0]
                w = z - mat @ coef
            else:
                w = z
            feasible = all(n @ w >= -1e-10 * np.linalg.norm(n) * scale for n in normals)
            dist = np.linalg.norm(w - z)
            if feasible and dist < best_dist - 1e-13 * scale:
                best, best_dist, best_set = w, dist, subset
    return best / s, len(best_set)


def _random_instances(rng, count, arbitrary_v):
    """Random (v, g_r, g_c, var, lam) with degenerate cases mixed in."""
    out = []
    for i in range(count):
        n = int(rng.integers(1, 9))
        var = 10.0 ** rng.uniform(-3, 1, n)
        g_r = rng.normal(size=n) * 10.0 ** rng.uniform(-2, 2)
        g_c = rng.normal(size=n) * 10.0 ** rng.uniform(-2, 2)
        kind = i % 10
        if kind == 0:  # parallel or antiparallel
            g_c = g_r * rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-1, 1)
        elif kind == 1:
            g_r = np.zeros(n)
        elif kind == 2:
            g_c = np.zeros(n)
        elif kind == 3 and i % 20 == 3:
            g_r, g_c = np.zeros(n), np.zeros(n)
        lam = rng.uniform(-5, 5) if i % 2 else rng.exponential(2.0)
        if arbitrary_v:
            v = rng.normal(size=n) * 10.0 ** rng.uniform(-2, 2)
        else:
            v = g_r + lam * g_c
        out.append((v, g_r, g_c, var, lam))
    return out


def _t(x, dtype=torch.float64):
    return torch.as_tensor(np.asarray(x), dtype=dtype)


def _design_rule(g_r, g_c, lam, var):
    """docs/ALGORITHM.md, "Exploration", step 3 verbatim (exact for lam ≥ 0)."""
    v = g_r + lam * g_c
    p, q = (v * var * g_r).sum(), (v * var * g_c).sum()
    if p < 0:
        return v - p / (g_r * var * g_r).sum() * g_r
    if q < 0:
        return v - q / (g_c * var * g_c).sum() * g_c
    return v


@pytest.mark.parametrize("arbitrary_v", [False, True], ids=["v=g_r+lam*g_c", "arbitrary_v"])
def test_projection_matches_independent_active_set_solver(arbitrary_v):
    rng = np.random.default_rng(1 if arbitrary_v else 0)
    instances = _random_instances(rng, 2000, arbitrary_v)
    active_counts = np.zeros(3, dtype=int)
    for v, g_r, g_c, var, lam in instances:
        if arbitrary_v:
            u, changed = project_to_cone(_t(v), _t(g_r), _t(g_c), _t(var))
        else:
            u, changed = policy_mgda(_t(g_r), _t(g_c), lam, _t(var))
        u = u.numpy()
        ref, n_active = _reference_projection(v, g_r, g_c, var)
        active_counts[n_active] += 1
        scale = np.sqrt(np.sum(var * v * v)) + 1e-12
        dist = np.sqrt(np.sum(var * (u - ref) ** 2))
        assert dist <= 1e-8 * scale, (v, g_r, g_c, var, lam, u, ref)
        for g in (g_r, g_c):
            g_scale = np.sqrt(np.sum(var * g * g))
            assert np.sum(g * var * u) >= -1e-9 * g_scale * scale
        margin = min(np.sum(v * var * g_r), np.sum(v * var * g_c))
        if abs(margin) > 1e-9 * scale * (np.sqrt(np.sum(var * (g_r**2 + g_c**2))) + 1e-300):
            assert bool(changed) == (margin < 0)
            assert bool(changed) == (np.sqrt(np.sum(var * (u - v) ** 2)) > 1e-12 * scale)
        if not bool(changed):
            np.testing.assert_array_equal(u, v)
        if not arbitrary_v and lam >= 0:  # the documented rule is exact for lam ≥ 0
            rule = _design_rule(g_r, g_c, lam, var)
            assert np.sqrt(np.sum(var * (u - rule) ** 2)) <= 1e-8 * scale
    # every case of the KKT enumeration is exercised (v ∈ span{g_r, g_c} never needs both planes)
    assert active_counts[0] > 100 and active_counts[1] > 100
    assert (active_counts[2] > 100) if arbitrary_v else (active_counts[2] == 0)


def test_projection_float32_batched_matches_reference():
    rng = np.random.default_rng(2)
    instances = [x for x in _random_instances(rng, 400, True) if len(x[0]) == 4]
    v, g_r, g_c, var = (np.stack([x[j] for x in instances]) for j in range(4))
    u, changed = project_to_cone(*(_t(a, torch.float32) for a in (v, g_r, g_c, var)))
    assert u.dtype == torch.float32 and changed.shape == (len(instances),)
    for k in range(len(instances)):
        ref, _ = _reference_projection(v[k], g_r[k], g_c[k], var[k])
        scale = np.sqrt(np.sum(var[k] * v[k] ** 2))
        assert np.sqrt(np.sum(var[k] * (u[k].double().numpy() - ref) ** 2)) <= 1e-4 * scale


# --------------------------------------------------------------------------------------------
# Hand cases
# --------------------------------------------------------------------------------------------


def test_inner_and_norm_by_hand():
    x, y, var = torch.tensor([1.0, 2.0]), torch.tensor([3.0, 4.0]), torch.tensor([1.0, 0.5])
    assert sigma_inner(x, y, var).item() == 7.0
    assert sigma_norm(torch.tensor([1.0, 1.0]), torch.tensor([9.0, 16.0])).item() == 5.0
    assert sigma_norm(torch.zeros(3), torch.ones(3)).item() == 0.0


def test_in_cone_is_returned_unchanged():
    g_r, g_c, var = torch.tensor([1.0, 0.0, 2.0]), torch.tensor([0.0, 1.0, 1.0]), torch.ones(3)
    u, changed = policy_mgda(g_r, g_c, 0.7, var)
    assert torch.equal(u, g_r + 0.7 * g_c) and not changed


def test_design_rule_branches():
    var = torch.ones(2)
    # ⟨v, g_r⟩ < 0: onto the g_r plane.
    u, changed = policy_mgda(torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 1.0]), 2.0, var)
    torch.testing.assert_close(u, torch.tensor([0.0, 2.0]))
    assert changed
    # ⟨v, g_c⟩ < 0 only: onto the g_c plane.
    u, changed = policy_mgda(torch.tensor([1.0, 1.0]), torch.tensor([-1.0, 0.0]), 0.5, var)
    torch.testing.assert_close(u, torch.tensor([0.0, 1.0]))
    assert changed


def test_negative_lam_where_the_simple_rule_is_wrong():
    g_r, g_c, var = torch.tensor([1.0, 0.0]), torch.tensor([1.0, 1.0]), torch.ones(2)
    # v = [-1, -2]: the rule would project onto the g_r plane -> [0, -2], outside the cone.
    assert sigma_inner(g_c, _t(_design_rule(g_r, g_c, -2.0, var)).float(), var) < 0
    u, changed = policy_mgda(g_r, g_c, -2.0, var)
    torch.testing.assert_close(u, torch.tensor([0.5, -0.5]))
    assert changed


def test_sigma_metric_matters():
    # With var = [4, 1] the g_c-plane projection of v is v − (⟨v,g⟩_Σ/⟨g,g⟩_Σ) g.
    g_r, g_c, var = torch.tensor([0.0, 1.0]), torch.tensor([-1.0, 1.0]), torch.tensor([4.0, 1.0])
    u, changed = policy_mgda(g_r, g_c, 0.0, var)  # v = g_r = [0, 1], ⟨v, g_c⟩_Σ = 1 ≥ 0
    assert not changed
    v = torch.tensor([2.0, 1.0])  # ⟨v, g_c⟩_Σ = -8 + 1 = -7, ⟨g_c, g_c⟩_Σ = 5
    u, changed = project_to_cone(v, g_r, g_c, var)
    torch.testing.assert_close(u, v + 7.0 / 5.0 * g_c)
    assert changed and abs(sigma_inner(g_c, u, var).item()) < 1e-6


def test_both_planes_active():
    e = torch.eye(3, dtype=torch.float64)
    var = torch.tensor([2.0, 0.5, 3.0], dtype=torch.float64)
    v = torch.tensor([-1.0, -2.0, 5.0], dtype=torch.float64)
    u, changed = project_to_cone(v, e[0], e[1], var)
    torch.testing.assert_close(u, torch.tensor([0.0, 0.0, 5.0], dtype=torch.float64))
    assert changed
    # obtuse normals: v in the polar cone projects onto the intersection line
    g_r = torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64)
    g_c = torch.tensor([-0.5, 1.0, 0.0], dtype=torch.float64)
    ones = torch.ones(3, dtype=torch.float64)
    u, changed = project_to_cone(-2.0 * g_r - 3.0 * g_c + 4.0 * e[2], g_r, g_c, ones)
    torch.testing.assert_close(u, 4.0 * e[2])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_parallel_and_antiparallel(dtype):
    var = torch.tensor([0.5, 2.0, 1.0], dtype=dtype)
    g = torch.tensor([1.0, -1.0, 2.0], dtype=dtype)
    v = torch.tensor([-3.0, 1.0, 0.5], dtype=dtype)  # ⟨v, g⟩_Σ = -1.5 - 2 + 1 = -2.5 < 0
    plane = v - sigma_inner(v, g, var) / sigma_inner(g, g, var) * g
    for g_c in (2.0 * g, -3.0 * g):  # half-space, or the plane itself: same answer here
        u, changed = project_to_cone(v, g, g_c, var)
        torch.testing.assert_close(u, plane)
        assert changed
    u, changed = project_to_cone(-v, g, -3.0 * g, var)  # antiparallel: K is the plane
    torch.testing.assert_close(u, -plane)
    assert changed
    u, changed = project_to_cone(-v, g, 2.0 * g, var)  # parallel: -v is in the half-space
    assert torch.equal(u, -v) and not changed
    for lam in (-2.0, -0.5, 0.0, 0.5, 3.0):  # policy_mgda with g_c ∥ g_r: never NaN
        for g_c in (2.0 * g, -3.0 * g):
            u, _ = policy_mgda(g, g_c, lam, var)
            assert torch.isfinite(u).all()
            assert sigma_inner(g, u, var) >= -1e-5 and sigma_inner(g_c, u, var) >= -1e-5


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_zero_gradients_no_nan(dtype):
    var = torch.tensor([0.1, 3.0], dtype=dtype)
    z = torch.zeros(2, dtype=dtype)
    g = torch.tensor([1.0, -2.0], dtype=dtype)
    v = torch.tensor([1.0, 1.0], dtype=dtype)  # ⟨v, g⟩_Σ = 0.1 - 6 < 0
    u, changed = project_to_cone(v, z, z, var)
    assert torch.equal(u, v) and not changed
    u, changed = project_to_cone(v, z, g, var)
    torch.testing.assert_close(u, v - sigma_inner(v, g, var) / sigma_inner(g, g, var) * g)
    assert changed
    u2, _ = project_to_cone(v, g, z, var)
    torch.testing.assert_close(u2, u)
    for lam in (-1.0, 0.0, 2.0):
        for g_r, g_c in ((z, z), (z, g), (g, z)):
            u, changed = policy_mgda(g_r, g_c, lam, var)
            assert torch.isfinite(u).all()
    u, changed = policy_mgda(z, z, 1.0, var)
    assert torch.equal(u, z) and not changed


# --------------------------------------------------------------------------------------------
# Lemma 2
# --------------------------------------------------------------------------------------------


def test_adaptive_step_matches_grid_search_of_the_hinge():
    rng = np.random.default_rng(3)
    count, n, grid = 600, 3, 4001
    var = 10.0 ** rng.uniform(-3, 1, (count, n))
    v = rng.normal(size=(count, n))
    g_m = rng.normal(size=(count, n))
    delta = rng.uniform(0.1, 3.0, count)
    s = np.sum(g_m * var * v, -1)
    eta_kl = delta / np.sqrt(np.sum(var * v * v, -1))
    kind = np.arange(count) % 6
    r = np.select(
        [kind == 0, kind == 1, kind == 2, kind == 3],
        [
            -np.abs(rng.normal(size=count)),
            np.zeros(count),
            s * eta_kl * rng.uniform(0.05, 0.95, count),  # r/s < η_KL when s > 0
            s * eta_kl * rng.uniform(1.05, 5.0, count),  # r/s > η_KL when s > 0
        ],
        rng.normal(size=count),
    )
    g_m[kind == 5] = 0.0  # s = 0 exactly
    s = np.sum(g_m * var * v, -1)
    assert (s > 0).sum() > 100 and (s < 0).sum() > 100
    eta = adaptive_step(_t(v), _t(g_m), _t(var), _t(r), _t(delta)).numpy()
    grid_eta = np.linspace(0.0, 1.0, grid)[None, :] * eta_kl[:, None]
    hinge = np.maximum(grid_eta * s[:, None] - r[:, None], 0.0)
    best = hinge.min(-1, keepdims=True)
    tol = 1e-12 * (np.abs(s) * eta_kl + np.abs(r) + 1.0)[:, None]
    largest = np.where(hinge <= best + tol, grid_eta, -np.inf).max(-1)
    np.testing.assert_allclose(eta, largest, rtol=0, atol=1.0 / (grid - 1) * eta_kl.max())
    # exact closed form per branch
    np.testing.assert_allclose(eta[s <= 0], eta_kl[s <= 0], rtol=1e-12)
    assert np.all(eta[(s > 0) & (r <= 0)] == 0.0)
    inside = (s > 0) & (r > 0)
    ratio = r[inside] / s[inside]
    np.testing.assert_allclose(eta[inside], np.minimum(eta_kl[inside], ratio), rtol=1e-12)
    assert ((s > 0) & (r > 0) & (r / np.where(s > 0, s, 1) < eta_kl)).sum() > 50
    assert ((s > 0) & (r / np.where(s > 0, s, 1) > eta_kl)).sum() > 50
    assert np.all((eta >= 0) & (eta <= eta_kl * (1 + 1e-12)))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_zero_direction_gives_zero_step(dtype):
    z = torch.zeros(2, 3, dtype=dtype)
    g_m = torch.randn(2, 3, dtype=dtype)
    var = torch.ones(3, dtype=dtype)
    for slack in (-1.0, 0.0, 1.0):
        eta = adaptive_step(z, g_m, var, slack, 2.0)
        assert torch.equal(eta, torch.zeros(2, dtype=dtype))
        loc = torch.randn(2, 3, dtype=dtype)
        assert torch.equal(shift_loc(loc, z, var, eta), loc)
    assert torch.equal(adaptive_step(z[0], z[0], var, 0.0, 0.0), torch.zeros((), dtype=dtype))


def test_shift_mahalanobis_length_is_within_the_budget():
    gen = torch.Generator().manual_seed(4)
    shape, n = (500,), 6
    dt = torch.float64
    var = 10.0 ** (torch.rand(*shape, n, generator=gen, dtype=dt) * 4 - 3)
    g_r, g_c, g_m, loc = (torch.randn(*shape, n, generator=gen, dtype=dt) for _ in range(4))
    lam = torch.rand(shape, generator=gen, dtype=dt) * 3
    slack = torch.randn(shape, generator=gen, dtype=dt)
    delta = torch.rand(shape, generator=gen, dtype=dt) * 3
    u, changed = policy_mgda(g_r, g_c, lam, var)
    eta = adaptive_step(u, g_m, var, slack, delta)
    mu_e = shift_loc(loc, u, var, eta)
    length = torch.sqrt(((mu_e - loc) ** 2 / var).sum(-1))
    torch.testing.assert_close(length, eta * sigma_norm(u, var))
    assert torch.all(length <= delta * (1 + 1e-12))
    full = eta == delta / sigma_norm(u, var)
    assert full.sum() > 50
    torch.testing.assert_close(length[full], delta[full])
    # the projected direction is in the cone, so the step Σu is too (⟨g, Σu⟩ = ⟨g, u⟩_Σ)
    step = mu_e - loc
    assert changed.sum() > 50
    assert torch.all((g_r * step).sum(-1) >= -1e-10) and torch.all((g_c * step).sum(-1) >= -1e-10)


def test_first_order_bounds_with_real_critics():
    """With g_r = ∇Q_r^UB and g_c = −∇Q_c^LB, the projected step raises Q_r and lowers Q_c."""
    torch.manual_seed(5)
    dt, n = torch.float64, 3
    q_r = torch.nn.Sequential(torch.nn.Linear(n, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
    other = torch.nn.Sequential(torch.nn.Linear(n, 16), torch.nn.Tanh(), torch.nn.Linear(16, 1))
    q_r, other = q_r.to(dt), other.to(dt)

    def q_c(x):  # cost rises with reward most of the time: the two gradients conflict
        return q_r(x) + 0.5 * other(x)

    mu = torch.randn(400, n, dtype=dt, requires_grad=True)
    var = torch.rand(400, n, dtype=dt) + 0.05
    (g_r,) = torch.autograd.grad(q_r(mu).sum(), mu)
    (g_c,) = torch.autograd.grad(-q_c(mu).sum(), mu)
    lam = torch.rand(400, dtype=dt) * 4
    with torch.no_grad():
        u, changed = policy_mgda(g_r, g_c, lam, var)
        eps = 1e-5
        step = eps * var * u
        d_r = (q_r(mu + step) - q_r(mu - step)).squeeze(-1) / (2 * eps)
        d_c = (q_c(mu + step) - q_c(mu - step)).squeeze(-1) / (2 * eps)
    assert changed.sum() > 20
    assert torch.all(d_r >= -1e-6) and torch.all(d_c <= 1e-6)


# --------------------------------------------------------------------------------------------
# Batching, dtypes, gradients, shape errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("per_sample_var", [False, True])
def test_leading_dims_equal_a_loop(per_sample_var):
    gen = torch.Generator().manual_seed(6)
    n = 5
    g_r, g_c, g_m, loc = (torch.randn(3, 4, n, generator=gen) for _ in range(4))
    g_c[0, 0] = -2.0 * g_r[0, 0]
    g_r[1, 1] = 0.0
    var = torch.rand(3, 4, n, generator=gen) + 0.1 if per_sample_var else torch.rand(n) + 0.1
    lam = torch.randn(3, 4, generator=gen) * 2
    slack = torch.randn(3, 4, generator=gen)
    delta = torch.rand(3, 4, generator=gen) + 0.5
    u, changed = policy_mgda(g_r, g_c, lam, var)
    eta = adaptive_step(u, g_m, var, slack, delta)
    mu = shift_loc(loc, u, var, eta)
    assert u.shape == (3, 4, n) and changed.shape == (3, 4) and eta.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            var_ij = var[i, j] if per_sample_var else var
            u1, c1 = policy_mgda(g_r[i, j], g_c[i, j], lam[i, j].item(), var_ij)
            e1 = adaptive_step(u1, g_m[i, j], var_ij, slack[i, j].item(), delta[i, j].item())
            torch.testing.assert_close(u[i, j], u1)
            assert bool(changed[i, j]) == bool(c1)
            torch.testing.assert_close(eta[i, j], e1)
            torch.testing.assert_close(mu[i, j], shift_loc(loc[i, j], u1, var_ij, e1))
    # scalar per-sample arguments broadcast
    torch.testing.assert_close(
        adaptive_step(u, g_m, var, 0.5, 1.0),
        adaptive_step(u, g_m, var, torch.full((3, 4), 0.5), torch.ones(3, 4)),
    )


def test_float64_preserved_and_gradients_do_not_crash():
    dt = torch.float64
    g_r = torch.tensor([[1.0, -2.0, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], dtype=dt)
    g_c = torch.tensor([[-1.0, 0.0, 2.0], [1.0, 0.0, 0.0], [-2.0, -2.0, -2.0]], dtype=dt)
    g_r.requires_grad_(True)
    g_c.requires_grad_(True)
    var = torch.tensor([0.5, 1.0, 2.0], dtype=dt, requires_grad=True)
    lam = torch.tensor([3.0, -1.0, 0.5], dtype=dt, requires_grad=True)
    u, _ = policy_mgda(g_r, g_c, lam, var)
    eta = adaptive_step(u, g_r, var, torch.tensor([0.1, -0.2, 0.3], dtype=dt), 1.0)
    mu = shift_loc(torch.zeros(3, 3, dtype=dt), u, var, eta)
    assert u.dtype == eta.dtype == mu.dtype == dt
    zero = torch.zeros(3, dtype=dt, requires_grad=True)
    (mu.sum() + eta.sum() + sigma_norm(zero, var)).backward()
    for t in (g_r, g_c, var, lam, zero):
        assert t.grad is not None and torch.isfinite(t.grad).all()


def test_shape_errors_name_the_shapes():
    with pytest.raises(ValueError, match=r"g_r \(3,\).*g_c \(4,\)"):
        policy_mgda(torch.ones(3), torch.ones(4), 1.0, torch.ones(3))
    with pytest.raises(ValueError, match="var"):
        sigma_inner(torch.ones(2, 3), torch.ones(2, 3), torch.ones(2))
    with pytest.raises(ValueError, match="Mismatched"):
        sigma_norm(torch.tensor(1.0), torch.tensor(1.0))
    with pytest.raises(ValueError, match="loc"):
        shift_loc(torch.ones(2), torch.ones(3), torch.ones(3), 0.1)
    with pytest.raises(ValueError, match="delta"):
        adaptive_step(torch.ones(2), torch.ones(2), torch.ones(2), 0.0, -1.0)


def test_adaptive_step_stop_when_rising():
    v, var = torch.tensor([3.0, 4.0]), torch.ones(2)  # η_KL = δ / 5
    rising, falling = torch.tensor([1.0, 0.0]), torch.tensor([-1.0, 0.0])
    # s = 3 > 0 with slack 0.3 > 0: Lemma 2 gives r/s = 0.1, the driving rule gives 0.
    assert adaptive_step(v, rising, var, 0.3, 1.0).item() == pytest.approx(0.1)
    assert adaptive_step(v, rising, var, 0.3, 1.0, stop_when_rising=True).item() == 0.0
    # s ≤ 0: both take the full KL step.
    assert adaptive_step(v, falling, var, -1.0, 1.0, stop_when_rising=True).item() == (
        pytest.approx(0.2))
