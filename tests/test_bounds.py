"""Bounds read off the critic ensembles (docs/ALGORITHM.md, "Bounds from the critics"), by hand.

Spreads are population standard deviations over the critics (``correction=0``) unless a test
asks for the sample one (``correction=1``).
"""

import math

import pytest
import torch

from coxq_torchrl.functional.bounds import (
    bound_cotangents,
    cost_cvar,
    cost_lower_bound,
    cost_lower_bound_grad,
    cost_mean,
    cost_mean_grad,
    cost_tail_mean,
    cvar_tail_size,
    episodic_to_q_limit,
    reward_mean,
    reward_upper_bound,
    reward_upper_bound_grad,
)

# N = 3 critics, B = 2 samples, M = 4 quantile slots (q[n, b, i]).
Q = torch.tensor(
    [
        [[0.0, 1.0, 2.0, 3.0], [4.0, 4.0, 4.0, 4.0]],
        [[2.0, 3.0, 4.0, 5.0], [1.0, 2.0, 3.0, 6.0]],
        [[1.0, 2.0, 3.0, 4.0], [0.0, 1.0, 1.0, 2.0]],
    ],
    dtype=torch.float64,
)
# Critic means m_n:
#   sample 0: 1.5, 3.5, 2.5 → mean 2.5; deviations −1, 1, 0 → var 2/3 → std √(2/3)
#   sample 1: 4, 3, 1 → mean 8/3; deviations 4/3, 1/3, −5/3 → var (16 + 1 + 25)/27 = 14/9
#             → std √14 / 3
MEAN = [2.5, 8 / 3]
STD_OF_MEANS = [math.sqrt(2 / 3), math.sqrt(14) / 3]


def _t(values):
    return torch.tensor(values, dtype=torch.float64)


def test_reward_mean_and_cost_mean():
    # mean over critics and all quantiles (equivalently the mean of the critic means)
    torch.testing.assert_close(reward_mean(Q), _t(MEAN))
    torch.testing.assert_close(cost_mean(Q), _t(MEAN))


@pytest.mark.parametrize("beta", [0.0, 3.0, 4.0])
def test_reward_upper_bound(beta):
    # UB = mean_n m_n + β · std_n m_n  (population std)
    expected = [MEAN[0] + beta * STD_OF_MEANS[0], MEAN[1] + beta * STD_OF_MEANS[1]]
    torch.testing.assert_close(reward_upper_bound(Q, beta), _t(expected))


def test_reward_upper_bound_uses_population_std():
    # Two critics with means 2 and 4: population std 1 (sample std would be √2).
    q = torch.tensor([[[1.0, 3.0]], [[3.0, 5.0]]])
    torch.testing.assert_close(reward_upper_bound(q, 4.0), torch.tensor([3.0 + 4.0 * 1.0]))


def test_single_critic_spread_is_zero_not_nan():
    q = Q[:1]
    torch.testing.assert_close(reward_upper_bound(q, 4.0), reward_mean(q))
    torch.testing.assert_close(cost_lower_bound(q, 0.5, 3.0), cost_cvar(q, 0.5))
    assert torch.isfinite(reward_upper_bound(q, 4.0)).all()


@pytest.mark.parametrize(
    ("fraction", "expected"),
    [
        # ceil(.5·4) = 2 slots (2, 3):
        #   s0: (2 + 3 + 4 + 5 + 3 + 4)/6 = 21/6;  s1: (4 + 4 + 3 + 6 + 1 + 2)/6 = 20/6
        (0.5, [21 / 6, 20 / 6]),
        # ceil(.25·4) = 1 slot (3): s0 (3 + 5 + 4)/3 = 4;  s1 (4 + 6 + 2)/3 = 4
        (0.25, [4.0, 4.0]),
        # ceil(13/25·4) = ceil(2.08) = 3 slots (1, 2, 3):
        #   s0: (1+2+3 + 3+4+5 + 2+3+4)/9 = 27/9;  s1: (4+4+4 + 2+3+6 + 1+1+2)/9 = 27/9
        (13 / 25, [3.0, 3.0]),
        # the whole distribution: the mean
        (1.0, MEAN),
    ],
)
def test_cost_cvar(fraction, expected):
    torch.testing.assert_close(cost_cvar(Q, fraction), _t(expected))


def test_cost_cvar_takes_the_upper_slots_by_index():
    # slot i stands for τ_i; the tail is the highest slots, not the largest values
    q = torch.tensor([[[9.0, 0.0, 1.0, 2.0]]])
    torch.testing.assert_close(cost_cvar(q, 0.5), torch.tensor([1.5]))


@pytest.mark.parametrize("beta", [0.0, 3.0])
def test_cost_lower_bound(beta):
    # tail slots 2 and 3 (fraction .5); per slot mean_n − β std_n, then the mean over slots
    #   s0 slot 2: (2, 4, 3) → 3, std √(2/3);   slot 3: (3, 5, 4) → 4, std √(2/3)
    #      LB = (3 + 4)/2 − β √(2/3)
    #   s1 slot 2: (4, 3, 1) → 8/3, std √14/3;  slot 3: (4, 6, 2) → 4, deviations 0, 2, −2
    #      → var 8/3, std √(8/3);  LB = (8/3 + 4)/2 − β (√14/3 + √(8/3))/2
    expected = [
        3.5 - beta * math.sqrt(2 / 3),
        (8 / 3 + 4) / 2 - beta * (math.sqrt(14) / 3 + math.sqrt(8 / 3)) / 2,
    ]
    torch.testing.assert_close(cost_lower_bound(Q, 0.5, beta), _t(expected))


def test_cost_lower_bound_is_not_the_mean_minus_spread_of_critic_cvars():
    # Per-slot spreads differ from the spread of the per-critic tail means when critics cross:
    # critic 0 tail (0, 2), critic 1 tail (2, 0): each critic's tail mean is 1 (spread 0), but
    # each slot has spread 1, so LB = 1 − β·1.
    q = torch.tensor([[[0.0, 2.0]], [[2.0, 0.0]]])
    torch.testing.assert_close(cost_lower_bound(q, 1.0, 3.0), torch.tensor([1.0 - 3.0]))


def test_bounds_keep_multi_dim_batch():
    q = torch.randn(4, 2, 3, 6)
    for out in (
        reward_mean(q),
        reward_upper_bound(q, 4.0),
        cost_cvar(q, 0.5),
        cost_lower_bound(q, 0.5, 3.0),
        cost_mean(q),
    ):
        assert out.shape == (2, 3)
    # sample (1, 2) by hand from its own (N, M) slice: upper 3 slots, mean over critics and slots
    torch.testing.assert_close(cost_cvar(q, 0.5)[1, 2], q[:, 1, 2, 3:].mean())


def test_bounds_order_lb_le_cvar_le_ub_with_positive_betas():
    q = torch.randn(5, 7, 8).sort(-1).values
    assert (cost_lower_bound(q, 0.5, 3.0) <= cost_cvar(q, 0.5) + 1e-6).all()
    assert (reward_upper_bound(q, 4.0) >= reward_mean(q) - 1e-6).all()
    assert (cost_cvar(q, 0.5) >= cost_mean(q) - 1e-6).all()  # sorted quantiles


# ---------------------------------------------------------------- CVaR tail size


@pytest.mark.parametrize(
    ("m", "fraction", "expected"),
    [
        (25, 13 / 25, 13),  # 13/25 · 25 = 13 exactly, despite float rounding
        (32, 0.5, 16),
        (1, 0.5, 1),  # ceil(.5) = 1
        (1000, 1e-6, 1),  # tiny fractions keep one slot
        (4, 1.0, 4),
        (10, 0.31, 4),  # ceil(3.1)
        (25, 7 / 25, 7),  # 0.28 · 25 = 7.000000000000001 in floats: still 7 slots
        (25, 14 / 25, 14),  # 14.000000000000002
        (10, 0.3, 3),
    ],
)
def test_cvar_tail_size(m, fraction, expected):
    assert cvar_tail_size(m, fraction) == expected


@pytest.mark.parametrize("fraction", [0, 0.0, 1.5, -0.1, float("nan"), "0.5", None])
def test_cvar_tail_size_bad_fraction(fraction):
    with pytest.raises(ValueError, match="fraction"):
        cvar_tail_size(25, fraction)


def test_cvar_tail_size_bad_num_quantiles():
    with pytest.raises(ValueError, match="num_quantiles"):
        cvar_tail_size(0, 0.5)


# ---------------------------------------------------------------- the cost limit on the Q scale


def test_episodic_to_q_limit_velocity():
    # (25 / 1000) / (1 − 0.99) = 0.025 / 0.01 = 2.5
    assert episodic_to_q_limit(25, 1000, 0.99) == pytest.approx(2.5, rel=1e-12)
    assert isinstance(episodic_to_q_limit(25, 1000, 0.99), float)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        ((10.0, 1000, 0.975), 0.4),  # navigation: 0.01 / 0.025
        ((0.0, 1000, 0.99), 0.0),
        ((25.0, 1000, 0.0), 0.025),  # γ = 0: one step's cost
        ((5, 1, 0.5), 10.0),  # 5 / 1 / 0.5
    ],
)
def test_episodic_to_q_limit_values(args, expected):
    assert episodic_to_q_limit(*args) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("args", "name"),
    [
        ((-1.0, 1000, 0.99), "episode_cost_limit"),
        ((float("nan"), 1000, 0.99), "episode_cost_limit"),
        (("25", 1000, 0.99), "episode_cost_limit"),
        ((25.0, 0, 0.99), "horizon"),
        ((25.0, 1000.0, 0.99), "horizon"),
        ((25.0, True, 0.99), "horizon"),
        ((25.0, 1000, 1.0), "gamma"),
        ((25.0, 1000, -0.1), "gamma"),
        ((25.0, 1000, 1.5), "gamma"),
    ],
)
def test_episodic_to_q_limit_errors(args, name):
    with pytest.raises(ValueError, match=name):
        episodic_to_q_limit(*args)


# ------------------------------------------------------------------- the per-family variants
def test_reward_upper_bound_sample_std_of_critic_means():
    # sample 0: critic means 1.5, 3.5, 2.5: sample var (1 + 1 + 0) / 2 = 1 → std 1
    # sample 1: critic means 4, 3, 1: sample var (16 + 1 + 25) / 9 / 2 = 7/3
    expected = [2.5 + 3.0 * 1.0, 8 / 3 + 3.0 * math.sqrt(7 / 3)]
    torch.testing.assert_close(reward_upper_bound(Q, 3.0, correction=1), _t(expected))


def test_reward_upper_bound_per_slot_sample_std():
    # Navigation / driving: per slot mean_n + β std_n (sample), then the mean over slots.
    # sample 0: slots (0,2,1), (1,3,2), (2,4,3), (3,5,4): each std 1, means 1, 2, 3, 4 → 2.5 + β
    # sample 1: slots (4,1,0) mean 5/3 var (49+4+25)/9/2 = 13/3; (4,2,1) mean 7/3 var 7/3;
    #           (4,3,1) mean 8/3 var 7/3; (4,6,2) mean 4 var 4
    s1 = [math.sqrt(13 / 3), math.sqrt(7 / 3), math.sqrt(7 / 3), 2.0]
    expected = [2.5 + 3.0, 8 / 3 + 3.0 * sum(s1) / 4]
    got = reward_upper_bound(Q, 3.0, correction=1, spread="per_slot")
    torch.testing.assert_close(got, _t(expected))


def test_reward_upper_bound_over_the_upper_slots():
    # fraction 0.5: slots 2, 3; per slot sample 0: (2,4,3), (3,5,4): means 3, 4, std 1 each
    got = reward_upper_bound(Q, 3.0, correction=1, spread="per_slot", fraction=0.5)
    assert got[0].item() == pytest.approx(3.5 + 3.0)


def test_cost_lower_bound_lower_tail_sample_std():
    # Driving / ORAC-as-authored: the lowest 2 slots; sample 0: (0,2,1), (1,3,2): means 1, 2,
    # sample std 1 each → LB = 1.5 − 3
    got = cost_lower_bound(Q, 0.5, 3.0, correction=1, tail="lower")
    assert got[0].item() == pytest.approx(1.5 - 3.0)
    torch.testing.assert_close(cost_tail_mean(Q, 0.5, "lower")[0], torch.tensor(1.5,
                                                                              dtype=Q.dtype))


def test_bad_spread_and_tail():
    with pytest.raises(ValueError, match="spread"):
        reward_upper_bound(Q, 3.0, spread="per_critic")
    with pytest.raises(ValueError, match="tail"):
        cost_lower_bound(Q, 0.5, 3.0, tail="middle")


# ------------------------------------------------------- closed-form gradients of the bounds
def _autograd_grad(fn, q):
    q = q.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(fn(q).sum(), q)
    return grad


@pytest.mark.parametrize("correction", [0, 1])
@pytest.mark.parametrize("spread", ["critic_means", "per_slot"])
@pytest.mark.parametrize("fraction", [1.0, 0.4])
def test_reward_upper_bound_grad_matches_autograd(correction, spread, fraction):
    q = torch.randn(5, 7, 25, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    expected = _autograd_grad(
        lambda x: reward_upper_bound(x, 4.0, correction=correction, spread=spread,
                                     fraction=fraction), q)
    got = reward_upper_bound_grad(q, 4.0, correction=correction, spread=spread,
                                  fraction=fraction)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("correction", [0, 1])
@pytest.mark.parametrize("tail", ["upper", "lower"])
@pytest.mark.parametrize("fraction", [1.0, 13 / 25])
def test_cost_lower_bound_grad_matches_autograd(correction, tail, fraction):
    q = torch.randn(5, 7, 25, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    expected = _autograd_grad(
        lambda x: cost_lower_bound(x, fraction, 3.0, correction=correction, tail=tail), q)
    got = cost_lower_bound_grad(q, fraction, 3.0, correction=correction, tail=tail)
    torch.testing.assert_close(got, expected, rtol=1e-12, atol=1e-14)


def test_cost_mean_grad_matches_autograd():
    q = torch.randn(3, 4, 6, dtype=torch.float64)
    torch.testing.assert_close(cost_mean_grad(q), _autograd_grad(cost_mean, q))


def test_bound_grads_where_the_ensemble_agrees_have_no_spread_term():
    # Identical critics: std = 0, whose autograd gradient is 0 (not NaN); only the mean remains.
    q = torch.randn(1, 2, 4, dtype=torch.float64).expand(3, 2, 4).clone()
    ub = reward_upper_bound_grad(q, 4.0)
    torch.testing.assert_close(ub, torch.full_like(q, 1 / (3 * 4)))
    torch.testing.assert_close(ub, _autograd_grad(lambda x: reward_upper_bound(x, 4.0), q))
    lb = cost_lower_bound_grad(q, 0.5, 3.0)
    torch.testing.assert_close(lb, _autograd_grad(lambda x: cost_lower_bound(x, 0.5, 3.0), q))
    assert torch.isfinite(lb).all()
    # One critic (population std 0 by definition): the bound is the mean, its gradient 1/k.
    one = torch.randn(1, 2, 4, dtype=torch.float64)
    torch.testing.assert_close(reward_upper_bound_grad(one, 4.0), torch.full_like(one, 0.25))


def test_bound_grads_reject_bad_shapes_of_spread_and_tail():
    q = torch.randn(2, 1, 4)
    with pytest.raises(ValueError, match="spread must be 'critic_means' or 'per_slot'"):
        reward_upper_bound_grad(q, 1.0, spread="slots")
    with pytest.raises(ValueError, match="tail must be 'upper' or 'lower'"):
        cost_lower_bound_grad(q, 0.5, 1.0, tail="middle")


def _bits(t: torch.Tensor) -> bytes:
    return t.contiguous().view(torch.uint8).numpy().tobytes()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("correction", [0, 1])
@pytest.mark.parametrize("spread", ["critic_means", "per_slot"])
@pytest.mark.parametrize(("reward_fraction", "cost_fraction", "tail"),
                         [(1.0, 13 / 25, "upper"), (0.4, 0.25, "lower"), (1.0, 1.0, "upper")])
@pytest.mark.parametrize("batch", [(), (1,), (16,)])
def test_bound_cotangents_in_one_pass_are_the_separate_gradients_to_the_bit(
    dtype, correction, spread, reward_fraction, cost_fraction, tail, batch
):
    # Exploration computes ∇Q_r^UB and −∇Q_c^LB in one pass; each must be bitwise the
    # function's own (the exploration outputs are pinned bit for bit), zeros' signs included.
    gen = torch.Generator().manual_seed(len(batch) + correction)
    q_r = torch.randn(5, *batch, 25, generator=gen).to(dtype)
    q_c = torch.randn(5, *batch, 25, generator=gen).to(dtype) * 0.1
    q_c[:, ..., 3] = 0.5  # one slot where the critics agree: std 0
    constants: dict = {}
    for _ in range(2):  # the second call reads the cached factors
        ct_r, ct_c = bound_cotangents(
            q_r, q_c, 4.0, 3.0, correction=correction, spread=spread,
            reward_fraction=reward_fraction, cost_fraction=cost_fraction, cost_tail=tail,
            constants=constants,
        )
        expected_r = reward_upper_bound_grad(q_r, 4.0, correction=correction, spread=spread,
                                             fraction=reward_fraction)
        expected_c = -cost_lower_bound_grad(q_c, cost_fraction, 3.0, correction=correction,
                                            tail=tail)
        assert ct_r.shape == q_r.shape and ct_c.shape == q_c.shape
        assert _bits(ct_r) == _bits(expected_r)
        assert _bits(ct_c) == _bits(expected_c)
    assert len(constants) == 1
