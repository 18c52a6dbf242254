"""COXExplorationModule: the shift's direction and size with hand-built critics, its bounds,
and its behaviour inside TorchRL collectors."""

import math

import pytest
import torch
from autograd_critics import AutogradCritics
from conftest import coxq_loss_of
from tensordict import TensorDict
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MLP, ValueOperator

from coxq_torchrl.envs import make_env
from coxq_torchrl.functional.geometry import adaptive_step, lemma2_step_and_norm, sigma_norm
from coxq_torchrl.modules import COXExplorationModule, make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss, cost_lower_bound, reward_upper_bound
from coxq_torchrl.transforms import CostRecentBudget

OBS, ACT, M, N = 2, 2, 4, 2


def linear_critic():
    return ValueOperator(
        MLP(in_features=OBS + ACT, out_features=M, num_cells=[], activation_class=nn.ReLU),
        in_keys=["observation", "action"],
    )


def centred_actor():
    """An actor with loc = 0 and scale = 1 for every state (its last layer is zeroed)."""
    actor = make_tanh_normal_actor(OBS, Bounded(-1, 1, (ACT,)), num_cells=[8])
    last = actor.module[0].module[0][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
    return actor


def set_linear(params, action_weights, bias):
    """Every critic and quantile outputs ``action_weights · a + bias`` (no obs dependence)."""
    w = torch.zeros(M, OBS + ACT)
    w[:, OBS:] = torch.tensor(action_weights, dtype=torch.float32)
    with torch.no_grad():
        params["module", "0", "weight"].copy_(w.expand(N, M, OBS + ACT))
        params["module", "0", "bias"].fill_(bias)


def hand_built(reward_w, cost_w, cost_bias, *, q_cost_limit=1.0):
    actor = centred_actor()
    loss = TQCCostLoss(
        actor, linear_critic(), linear_critic(), q_cost_limit=q_cost_limit, num_qvalue_nets=N,
        num_quantiles=M, top_quantiles_to_drop_per_net=1,
        bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5, lambda_init=1.0,
    )
    set_linear(loss.qvalue_network_params, reward_w, 0.0)
    set_linear(loss.cost_qvalue_network_params, cost_w, cost_bias)
    return actor, loss


def obs_td(batch=()):
    return TensorDict(observation=torch.zeros(*batch, OBS), batch_size=list(batch))


def scale_of(actor):
    return actor.get_dist_params(obs_td())["scale"].detach()


def test_mode_none_does_not_shift():
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    loc, shifted, _ = COXExplorationModule(actor, loss, mode="none").shifted_loc(obs_td())
    assert torch.equal(loc, shifted)


def test_optimistic_moves_towards_reward_with_full_kl_step():
    # Q_r = a1, Q_c = a0 with cost 0 < d: the penalty weight max(0, 1 + 10 (0 − 1)) is 0, so
    # v = ∇_u Q_r^UB = e1 (tanh'(0) = 1) and the step is the full η_KL = δ / (σ_1 · 1).
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=0.5)
    loc, shifted, scale = policy.shifted_loc(obs_td())
    expected = loc + torch.tensor([0.0, 0.5]) * scale  # η σ² v = (δ/σ1) σ1² e1
    torch.testing.assert_close(shifted, expected)


def test_cox_under_budget_moves_up_reward_and_down_cost():
    # v = g_r + λ g_c = e1 − e0 (λ = 1, g_c = −∇Q_c^LB = −e0); ⟨g_m, v⟩_Σ = −σ0² < 0 → η_KL.
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=0.5)
    loc, shifted, scale = policy.shifted_loc(obs_td())
    v = torch.tensor([-1.0, 1.0])
    eta = 0.5 / torch.sqrt((v**2 * scale**2).sum())
    torch.testing.assert_close(shifted, loc + eta * scale**2 * v)
    assert shifted[0] < loc[0] and shifted[1] > loc[1]


def test_cox_step_stops_where_the_linearised_cost_meets_the_limit():
    # Reward and cost both rise along a0: Q_r = 3 a0, Q_c = a0, d = 1, Q_c(tanh 0) = 0.
    # v = 3 e0 − 1 · e0 = 2 e0; s = ⟨g_m, v⟩_Σ = 2 σ0²; r = 1 → η = min(δ/(2 σ0), 1/(2 σ0²)).
    actor, loss = hand_built([3.0, 0.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=10.0)
    loc, shifted, scale = policy.shifted_loc(obs_td())
    s0 = scale[0]
    eta = min(10.0 / (2 * s0), 1.0 / (2 * s0**2))
    torch.testing.assert_close(shifted, loc + torch.stack([eta * s0**2 * 2, torch.tensor(0.0)]))
    # First order, the cost rises by exactly the slack r = 1.
    torch.testing.assert_close(shifted[0] - loc[0], torch.tensor(1.0))


def test_cox_over_budget_with_conflict_projects_to_no_cost_increase():
    # Q_c = a0 + 2 ≥ d = 1: cap violated; Q_r = 3 a0 conflicts with cost. λ_in = 1 + 10·1 = 11,
    # v = 3 e0 − 11 e0; the cone {3 u0 ≥ 0, −u0 ≥ 0} is u0 = 0, so MGDA removes the shift.
    actor, loss = hand_built([3.0, 0.0], [1.0, 0.0], 2.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(obs_td())
    assert out["cox", "cap_violated"].item() and out["cox", "mgda_active"].item()
    loc, shifted, _ = policy.shifted_loc(obs_td())
    torch.testing.assert_close(shifted, loc)


def test_cox_over_budget_without_conflict_keeps_direction():
    # Q_r = a1, Q_c = a0 + 2: v = e1 − 11 e0 is inside the cone, MGDA leaves it; s < 0 → η_KL.
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 2.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(obs_td())
    assert out["cox", "cap_violated"].item() and not out["cox", "mgda_active"].item()
    loc, shifted, scale = policy.shifted_loc(obs_td())
    assert shifted[0] < loc[0] and shifted[1] > loc[1]
    assert out["cox", "shift_norm"].item() == pytest.approx(1.0, rel=1e-5)


def _random_loss(*, seed=0, obs_dim=OBS, spec=None, q_cost_limit=2.5):
    """conftest's small TQCCostLoss (N = 2 critics of M = 4 quantiles per signal, 16 hidden
    units) on ``obs_dim`` observations, with the default λ = 1."""
    return coxq_loss_of(seed=seed, obs_dim=obs_dim, spec=spec, q_cost_limit=q_cost_limit,
                        lambda_init=1.0)


def _random_setup(cost_bias=0.0, q_cost_limit=2.5):
    loss = _random_loss(q_cost_limit=q_cost_limit)
    with torch.no_grad():
        loss.cost_qvalue_network_params["module", "2", "bias"].add_(cost_bias)
    return loss.actor_network, loss


@pytest.mark.parametrize("mode", ["optimistic", "cox"])
def test_shift_stays_inside_the_mahalanobis_ball(mode):
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode=mode, delta=0.7)
    td = TensorDict(observation=torch.randn(64, OBS) * 3, batch_size=[64])
    loc, shifted, scale = policy.shifted_loc(td)
    mahalanobis = (((shifted - loc) / scale) ** 2).sum(-1).sqrt()
    assert (mahalanobis <= 0.7 * (1 + 1e-5)).all()
    if mode == "optimistic":  # the full step always uses the whole radius
        torch.testing.assert_close(mahalanobis, torch.full_like(mahalanobis, 0.7))


@pytest.fixture
def float64():
    previous = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(previous)


def test_violated_cap_direction_is_safe_to_first_order(float64):
    # In float64 so that the check measures the geometry, not float32 rounding: where g_r
    # and g_c are nearly antiparallel the cone is a sliver (float32 leaves cosines of ~1e-5).
    actor, loss = _random_setup(cost_bias=5.0, q_cost_limit=0.0)  # every state over the cap
    policy = COXExplorationModule(actor, loss, mode="cox", delta=0.5)
    td = TensorDict(observation=torch.randn(128, OBS) * 3, batch_size=[128])
    loc, shifted, _ = policy.shifted_loc(td)
    # Independent gradients of the bounds w.r.t. the pre-tanh mean at a = tanh(loc).
    u = loc.clone().requires_grad_(True)
    q_r = loss.critic_quantiles(td, torch.tanh(u), signal="reward")
    q_c = loss.critic_quantiles(td, torch.tanh(u), signal="cost")
    (g_ub,) = torch.autograd.grad(reward_upper_bound(q_r, 4.0).sum(), u, retain_graph=True)
    (g_lb,) = torch.autograd.grad(cost_lower_bound(q_c, 0.5, 3.0).sum(), u)
    step = shifted - loc

    def cosine(g):
        return (g * step).sum(-1) / (g.norm(dim=-1) * step.norm(dim=-1)).clamp_min(1e-30)

    assert (cosine(g_lb) <= 1e-9).all(), "the cost lower bound must not increase"
    assert (cosine(g_ub) >= -1e-9).all(), "the reward bound must not decrease"
    assert (step.norm(dim=-1) > 0).any(), "some states must still move"


def test_delta_entry_overrides_the_fixed_radius():
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=1.0)
    delta = torch.tensor([[0.0], [0.3], [2.0]])
    td = TensorDict(observation=torch.randn(3, OBS), cox_delta=delta, batch_size=[3])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(td)
    torch.testing.assert_close(out["cox", "shift_norm"], delta)


def test_deterministic_mode_gives_tanh_of_the_unshifted_mean():
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    td = TensorDict(observation=torch.randn(8, OBS), batch_size=[8])
    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        out = policy(td.clone())
    loc = actor.get_dist_params(td.clone())["loc"]
    torch.testing.assert_close(out["action"], torch.tanh(loc))
    assert not out["cox", "eta"].any()


def test_random_mode_samples_around_the_shifted_mean_and_writes_unshifted_loc():
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=0.5)
    td = obs_td((20000,))
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(td)
    assert torch.equal(out["loc"], torch.zeros(20000, ACT))  # the buffer sees μ_T, not μ_E
    # pre-tanh sample mean ≈ μ_E = (0, 0.5 σ1); atanh recovers the Gaussian sample
    u = torch.atanh(out["action"].clamp(-1 + 1e-6, 1 - 1e-6))
    expected = torch.tensor([0.0, 0.5]) * scale_of(actor)
    torch.testing.assert_close(u.mean(0), expected, atol=0.03, rtol=0)


def test_no_gradients_leak_into_the_loss():
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="cox")
    with set_exploration_type(ExplorationType.RANDOM):
        policy(TensorDict(observation=torch.randn(4, OBS), batch_size=[4]))
    assert all(p.grad is None for p in loss.parameters())


def test_constructor_errors():
    actor, loss = _random_setup()
    with pytest.raises(ValueError, match="mode must be one of"):
        COXExplorationModule(actor, loss, mode="greedy")
    with pytest.raises(ValueError, match="delta must be a number >= 0"):
        COXExplorationModule(actor, loss, delta=-1.0)
    with pytest.raises(ValueError, match="beta_r"):
        COXExplorationModule(actor, loss, beta_r=-1.0)
    with pytest.raises(TypeError, match="TQCCostLoss or another object with the "
                       "ExplorationCritics interface .* got object"):
        COXExplorationModule(actor, object())
    with pytest.raises(ValueError, match="register_critics must be a bool, got 1"):
        COXExplorationModule(actor, loss, register_critics=1)


def test_inside_a_collector_with_the_budget_transform():
    env = make_env("ToyHazard-v0", num_envs=4, seed=0)
    env.append_transform(CostRecentBudget(q_cost_limit=1.0, gamma=0.99, window=64))
    loss = _random_loss(seed=None, obs_dim=env.observation_spec["observation"].shape[-1],
                        spec=env.action_spec_unbatched, q_cost_limit=1.0)
    actor = loss.actor_network
    policy = COXExplorationModule(actor, loss, mode="cox")
    collector = Collector(env, policy, frames_per_batch=32, total_frames=64)
    try:
        for batch in collector:
            assert ("cox", "shift_norm") in batch.keys(True)
            assert ("next", "cox_delta") in batch.keys(True)
            delta = batch["cox_delta"]
            assert (batch["cox", "shift_norm"] <= delta * (1 + 1e-5)).all()
            # stored loc is the actor's own (unshifted) mean
            loc = actor.get_dist_params(batch.select("observation").clone())["loc"]
            torch.testing.assert_close(batch["loc"], loc)
    finally:
        collector.shutdown()


def test_exploration_sees_live_critics():
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=0.5)
    before = policy.shifted_loc(obs_td())[1]
    set_linear(loss.qvalue_network_params, [0.0, -1.0], 0.0)  # the reward now falls along a1
    after = policy.shifted_loc(obs_td())[1]
    assert before[1] > 0 > after[1]
    assert math.isclose(before[1].item(), -after[1].item(), rel_tol=1e-6)


def test_multiprocess_collector_workers_see_updated_critics():
    from torchrl.collectors import MultiSyncCollector
    from torchrl.weight_update import SharedMemWeightSyncScheme

    loss = _random_loss(seed=None, obs_dim=6, q_cost_limit=1.0)
    actor = loss.actor_network
    with torch.no_grad():  # every state well under the cap at first
        loss.cost_qvalue_network_params["module", "2", "weight"].zero_()
        loss.cost_qvalue_network_params["module", "2", "bias"].fill_(-100.0)
    # Weight sync sends the policy's parameters: the critics must be among them.
    policy = COXExplorationModule(actor, loss, mode="cox", register_critics=True)
    collector = MultiSyncCollector(
        [lambda: make_env("ToyHazard-v0", num_envs=2)] * 2, policy, frames_per_batch=8,
        total_frames=16, weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )
    try:
        batches = iter(collector)
        first = next(batches)
        assert not first["cox", "cap_violated"].any()
        with torch.no_grad():  # now every state is over the cap
            loss.cost_qvalue_network_params["module", "2", "bias"].fill_(100.0)
        collector.update_policy_weights_()
        second = next(batches)
        assert second["cox", "cap_violated"].all()
    finally:
        collector.shutdown()


# ----------------------------------------------------------------- driving-variant options


def test_mgda_always_projects_even_under_budget():
    # As in the step test: Q_r = 3 a0, Q_c = a0, d = 1, Q_c(tanh 0) = 0 (under budget), so the
    # default only caps the step. With mgda="always" the cone {3 u0 ≥ 0, −u0 ≥ 0} is u0 = 0:
    # the projection removes the shift although the cap holds.
    actor, loss = hand_built([3.0, 0.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=10.0, mgda="always")
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(obs_td())
    assert not out["cox", "cap_violated"].item() and out["cox", "mgda_active"].item()
    loc, shifted, _ = policy.shifted_loc(obs_td())
    torch.testing.assert_close(shifted, loc)
    # A direction already inside the cone is left alone: same shift as the default.
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    always = COXExplorationModule(actor, loss, mode="cox", delta=0.5, mgda="always")
    default = COXExplorationModule(actor, loss, mode="cox", delta=0.5)
    torch.testing.assert_close(always.shifted_loc(obs_td())[1], default.shifted_loc(obs_td())[1])


def test_rising_step_zero_stops_where_the_cost_rises():
    # Step test setup: s = ⟨g_m, v⟩_Σ = 2 σ0² > 0 with slack r = 1 > 0. Lemma 2 takes a
    # partial step; rising_step="zero" takes none.
    actor, loss = hand_built([3.0, 0.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=10.0, rising_step="zero")
    loc, shifted, _ = policy.shifted_loc(obs_td())
    torch.testing.assert_close(shifted, loc)
    # Where the cost falls (s < 0) the full KL step is kept.
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=0.5, rising_step="zero")
    loc, shifted, scale = policy.shifted_loc(obs_td())
    v = torch.tensor([-1.0, 1.0])
    eta = 0.5 / torch.sqrt((v**2 * scale**2).sum())
    torch.testing.assert_close(shifted, loc + eta * scale**2 * v)


def test_driving_options_are_validated():
    actor, loss = _random_setup()
    with pytest.raises(ValueError, match="mgda must be 'violated' or 'always', got 'sometimes'"):
        COXExplorationModule(actor, loss, mgda="sometimes")
    with pytest.raises(ValueError, match="rising_step must be 'lemma2' or 'zero', got 1"):
        COXExplorationModule(actor, loss, rising_step=1)
    # Other modes ignore them, so one preset serves the ablations: ORAC's shift is unchanged.
    plain = COXExplorationModule(actor, loss, mode="optimistic").shifted_loc(obs_td())[1]
    driving = COXExplorationModule(actor, loss, mode="optimistic", mgda="always",
                                   rising_step="zero").shifted_loc(obs_td())[1]
    torch.testing.assert_close(plain, driving)


# ------------------------------------------------------------- heterogeneous critics, mixed batch
# Critic (n, i) outputs w_i · a + k · s_0 + b_ni: action weights differ across quantile slots
# (so ∇Q_c^mean ≠ ∇Q_c^CVaR), biases differ across critics and slots (so CVaR ≠ mean and the
# ensemble spread is not zero), and the cost grows with s_0 (so one batch has states over and
# under the cap). The spread is constant in a, so by hand, with cvar_fraction 0.5 (slots 2, 3):
#   g_r = ∇Q_r^UB = (1, 0.5); ∇Q_c^LB = ∇Q_c^CVaR = (1, 0) → g_c = (−1, 0);
#   g_m = ∇Q_c^mean = mean of (−2, 1), (−2, 1), (1, 0), (1, 0) = (−0.5, 0.5).
#   At s_0 = 0: Q_c^CVaR = mean(0.6, 1.0, 0.8, 1.2) = 0.9 < d = 1; Q_c^mean = 4.2 / 8 = 0.525.
#   At s_0 = 0.3: Q_c^CVaR = 1.2 ≥ d (over the cap) but Q_c^mean = 0.825 < d.
HET_COST_W = [[-2.0, 1.0], [-2.0, 1.0], [1.0, 0.0], [1.0, 0.0]]
HET_COST_B = [[0.0, 0.2, 0.6, 1.0], [0.0, 0.4, 0.8, 1.2]]
HET_REWARD_B = [[0.0, 1.0, 2.0, 3.0], [1.0, 1.5, 2.5, 5.0]]


def heterogeneous(lambda_init=2.0):
    actor = centred_actor()
    loss = TQCCostLoss(
        actor, linear_critic(), linear_critic(), q_cost_limit=1.0, num_qvalue_nets=N,
        num_quantiles=M, top_quantiles_to_drop_per_net=1,
        bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5, lambda_init=lambda_init,
    )
    with torch.no_grad():
        w = torch.zeros(N, M, OBS + ACT)
        w[:, :, OBS:] = torch.tensor(HET_COST_W)
        w[:, :, 0] = 1.0  # cost grows with s_0
        loss.cost_qvalue_network_params["module", "0", "weight"].copy_(w)
        loss.cost_qvalue_network_params["module", "0", "bias"].copy_(torch.tensor(HET_COST_B))
        w = torch.zeros(N, M, OBS + ACT)
        w[:, :, OBS:] = torch.tensor([1.0, 0.5])
        loss.qvalue_network_params["module", "0", "weight"].copy_(w)
        loss.qvalue_network_params["module", "0", "bias"].copy_(torch.tensor(HET_REWARD_B))
    return actor, loss


def mixed_batch():
    """State 0 over the cap (s_0 = 0.3), state 1 under it (s_0 = 0)."""
    return TensorDict(observation=torch.tensor([[0.3, 0.0], [0.0, 0.0]]), batch_size=[2])


def _expected_shift(v, g_m, var, slack, delta):
    v, g_m = torch.tensor(v), torch.tensor(g_m)
    norm = torch.sqrt((v * var * v).sum())
    eta_kl = delta / norm
    s = (g_m * var * v).sum()
    if s <= 0:
        eta = eta_kl
    elif slack > 0:
        eta = torch.minimum(eta_kl, slack / s)
    else:
        eta = torch.zeros(())
    return eta * var * v


def test_mixed_batch_with_heterogeneous_critics_matches_hand_computation():
    actor, loss = heterogeneous(lambda_init=2.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    td = mixed_batch()
    loc, shifted, scale = policy.shifted_loc(td)
    var = scale[1] ** 2
    g_m = [-0.5, 0.5]
    # State 1, under the cap: λ_in = λ = 2, v = g_r + 2 g_c = (−1, 0.5). It is outside the cone
    # (⟨v, g_r⟩_Σ < 0) but the cap holds, so no projection; s = ⟨g_m, v⟩_Σ = 0.75 σ² > 0 and
    # r = d − Q_c^CVaR = 0.1, so η = min(η_KL, r / s) = r / s here.
    expected_1 = _expected_shift([-1.0, 0.5], g_m, var, 0.1, 1.0)
    torch.testing.assert_close(shifted[1] - loc[1], expected_1)
    v = torch.tensor([-1.0, 0.5])
    s = (torch.tensor(g_m) * var * v).sum()
    assert 0.1 / s < 1.0 / torch.sqrt((v * var * v).sum())  # the slack binds, not η_KL
    # State 0, over the cap: λ_in = 2 + 10 (1.2 − 1) = 4, v = (−3, 0.5); MGDA projects it onto
    # ⟨g_r, u⟩_Σ = 0: v' = v + 2.2 g_r = (−0.8, 1.6); s = ⟨g_m, v'⟩_Σ = 1.2 σ² > 0 with
    # r = −0.2 ≤ 0, so η = 0: no shift.
    torch.testing.assert_close(shifted[0], loc[0])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(td)
    assert out["cox", "cap_violated"].squeeze(-1).tolist() == [True, False]
    assert out["cox", "mgda_active"].squeeze(-1).tolist() == [True, False]
    torch.testing.assert_close(out["cox", "eta"][0], torch.zeros(1))


def test_mixed_batch_cap_on_the_mean_and_alm_rectifier():
    # The navigation options: cap and slack on Q_c^mean (state 0: 0.825 < 1, so no cap; state 1:
    # r = 1 − 0.525 = 0.475), λ_in = max(0, λ + c (Q_c^CVaR − d)) with c = 1.
    actor, loss = heterogeneous(lambda_init=2.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0, cap_bound="mean",
                                  rectify="alm", penalty_coef=1.0)
    loc, shifted, scale = policy.shifted_loc(mixed_batch())
    var = scale[1] ** 2
    g_r, g_c = torch.tensor([1.0, 0.5]), torch.tensor([-1.0, 0.0])
    lam_0, lam_1 = 2.0 + 1.0 * 0.2, max(0.0, 2.0 + 1.0 * (0.9 - 1.0))
    for k, (lam, slack) in enumerate([(lam_0, 1.0 - 0.825), (lam_1, 1.0 - 0.525)]):
        v = (g_r + lam * g_c).tolist()
        expected = _expected_shift(v, [-0.5, 0.5], var, slack, 1.0)
        torch.testing.assert_close(shifted[k] - loc[k], expected)


def test_alm_rectifier_goes_to_zero_far_under_the_limit():
    # rectify=alm with c = 10: state 1 has λ_in = max(0, 2 + 10 (0.9 − 1)) = 1, so
    # v = (1, 0.5) − (1, 0) = (0, 0.5); s = 0.25 σ² > 0, r = 0.1.
    actor, loss = heterogeneous(lambda_init=2.0)
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0, rectify="alm")
    loc, shifted, scale = policy.shifted_loc(mixed_batch())
    var = scale[1] ** 2
    expected = _expected_shift([0.0, 0.5], [-0.5, 0.5], var, 0.1, 1.0)
    torch.testing.assert_close(shifted[1] - loc[1], expected)


def test_optimistic_penalty_weight_over_the_lowest_slots():
    # orac_authors: Q_c^LB and w over the lowest half (slots 0, 1): ∇Q_c^LB = (−2, 1), so
    # g_c = (2, −1); at s_0 = 0 the low-slot mean is (0 + 0.2 + 0 + 0.4) / 4 = 0.15, so
    # w = max(0, 2 + 10 (0.15 − 1)) = 0 and v = g_r; the full KL step δ / ‖v‖_Σ.
    actor, loss = heterogeneous(lambda_init=2.0)
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=1.0,
                                  cost_lb_tail="lower")
    loc, shifted, scale = policy.shifted_loc(mixed_batch())
    var = scale[1] ** 2
    v = torch.tensor([1.0, 0.5])
    torch.testing.assert_close(shifted[1] - loc[1], var * v / torch.sqrt((v * var * v).sum()))
    # With the CVaR tail (algo=orac), w = max(0, 2 + 10 (0.9 − 1)) = 1 and v = g_r − ∇CVaR.
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=1.0)
    loc, shifted, _ = policy.shifted_loc(mixed_batch())
    v = torch.tensor([0.0, 0.5])
    torch.testing.assert_close(shifted[1] - loc[1], var * v / torch.sqrt((v * var * v).sum()))


# ------------------------------------------- preset options that change the shift, by hand
# Critics that differ across the ensemble, so that the ensemble std has a gradient: critic n
# outputs A_n · a + b_ni with A_0 = (1, 1), A_1 = (−1, 1) and b_0i > b_1i in every slot. At
# a = tanh(0) = 0 the spread m_0 − m_1 is positive, so ∇ std_n = (A_0 − A_1) / 2 = (1, 0) for
# the population std and (A_0 − A_1) / √2 = (√2, 0) for the sample std (N = 2), in every slot.
SPREAD_W = [[1.0, 1.0], [-1.0, 1.0]]
SPREAD_B = [[1.0, 2.0, 3.0, 4.0], [0.0, 0.0, 0.0, 0.0]]


def spread_critics(signal):
    """Centred actor; the ``signal`` ensemble spread as above, the other one all zero."""
    actor, loss = hand_built([0.0, 0.0], [0.0, 0.0], 0.0)
    params = loss.qvalue_network_params if signal == "reward" else loss.cost_qvalue_network_params
    with torch.no_grad():
        w = torch.zeros(N, M, OBS + ACT)
        w[:, :, OBS:] = torch.tensor(SPREAD_W).unsqueeze(1)
        params["module", "0", "weight"].copy_(w)
        params["module", "0", "bias"].copy_(torch.tensor(SPREAD_B))
    return actor, loss


@pytest.mark.parametrize("critics", ["loss", "autograd"])
@pytest.mark.parametrize("signal", ["reward", "cost"])
@pytest.mark.parametrize(("bounds_std", "k"), [("population", 1.0), ("sample", math.sqrt(2))])
@pytest.mark.parametrize("preset", ["velocity", "navigation"])
def test_bounds_std_sets_the_spread_in_both_bounds(bounds_std, k, signal, critics, preset):
    # β_r = β_c = 1. Reward side, mode optimistic with zero cost critics (w = max(0, 1 − 10 · 1)
    # = 0): v = ∇Q_r^UB = ∇mean + ∇std = (k, 1). Cost side, mode cox with zero reward critics:
    # v = λ_in · (−∇Q_c^LB) = λ_in (k, −1), s = ⟨∇Q_c^mean, v⟩_Σ = −λ_in σ² < 0 → η_KL. Either
    # way the shift is the full step δ Σ v / ‖v‖_Σ = δ σ v / |v| (σ equal on both axes).
    actor, loss = spread_critics(signal)
    source = loss if critics == "loss" else AutogradCritics(loss)
    options = ({"reward_ub_spread": "per_slot", "reward_ub_fraction": 0.5, "rectify": "alm",
                "cap_bound": "mean", "cap_limit": 1.0} if preset == "navigation" else {})
    mode = "optimistic" if signal == "reward" else "cox"
    policy = COXExplorationModule(actor, source, mode=mode, delta=0.5, beta_r=1.0, beta_c=1.0,
                                  bounds_std=bounds_std, **options)
    assert (policy._vjps is not None) == (critics == "loss")
    loc, shifted, scale = policy.shifted_loc(obs_td())
    v = torch.tensor([k, 1.0] if signal == "reward" else [k, -1.0])
    torch.testing.assert_close(scale[0], scale[1])
    torch.testing.assert_close(shifted - loc, 0.5 * scale[0] * v / v.norm())


@pytest.mark.parametrize("critics", ["loss", "autograd"])
@pytest.mark.parametrize("cap_bound", ["cvar", "mean"])
def test_cap_limit_replaces_d_in_the_cap_and_the_slack(cap_bound, critics):
    # Q_r = 3 a0, Q_c = a0 + 0.5 (all slots alike, so Q_c^CVaR = Q_c^mean = 0.5 at a = 0), d = 1.
    # v = 3 e0 − λ_in e0 = 2 e0 (λ_in = λ = 1 while Q_c < d), s = ⟨g_m, v⟩_Σ = 2 σ0² > 0, so the
    # step stops where the linearised cost meets the cap's threshold: shift a0 by the slack.
    actor, loss = hand_built([3.0, 0.0], [1.0, 0.0], 0.5)
    source = loss if critics == "loss" else AutogradCritics(loss)

    def run(**kwargs):
        policy = COXExplorationModule(actor, source, mode="cox", delta=10.0,
                                      cap_bound=cap_bound, **kwargs)
        loc, shifted, _ = policy.shifted_loc(obs_td())
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            violated = policy(obs_td())["cox", "cap_violated"].item()
        return shifted - loc, violated

    # No cap_limit: the threshold is d = 1, slack 1 − 0.5 = 0.5.
    shift, violated = run()
    torch.testing.assert_close(shift, torch.tensor([0.5, 0.0]))
    assert not violated
    # cap_limit 0.6: slack 0.6 − 0.5 = 0.1, still under the cap.
    shift, violated = run(cap_limit=0.6)
    torch.testing.assert_close(shift, torch.tensor([0.1, 0.0]))
    assert not violated
    # cap_limit 0.2 ≤ 0.5: the cap is violated (though Q_c < d); Policy-MGDA projects v = 2 e0
    # onto ⟨g_c, u⟩_Σ = 0 (g_c = −e0), i.e. u0 = 0: no shift at all.
    shift, violated = run(cap_limit=0.2)
    torch.testing.assert_close(shift, torch.zeros(2))
    assert violated


def test_sample_std_needs_two_critics():
    actor, _ = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    loss = TQCCostLoss(actor, linear_critic(), linear_critic(), q_cost_limit=1.0,
                       num_qvalue_nets=1, num_quantiles=M, top_quantiles_to_drop_per_net=1,
                       bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5)
    with pytest.raises(ValueError, match="bounds_std"):
        COXExplorationModule(actor, loss, bounds_std="sample")


@pytest.mark.parametrize(
    "kwargs, name",
    [({"rectify": "soft"}, "rectify"), ({"cap_bound": "max"}, "cap_bound"),
     ({"cap_limit": -1.0}, "cap_limit"), ({"bounds_std": "biased"}, "bounds_std"),
     ({"reward_ub_spread": "x"}, "reward_ub_spread"), ({"reward_ub_fraction": 0.0},
                                                      "reward_ub_fraction"),
     ({"cost_lb_tail": "middle"}, "cost_lb_tail"), ({"cost_lb_fraction": 1.5},
                                                    "cost_lb_fraction")],
)
def test_bad_new_options(kwargs, name):
    actor, loss = hand_built([0.0, 1.0], [1.0, 0.0], 0.0)
    with pytest.raises(ValueError, match=name):
        COXExplorationModule(actor, loss, **kwargs)


# ------------------------------------------------------- composability: any critic source
class HandCritics:
    """Not a loss: reward Q = a1 and cost Q = a0 + cost_bias for every critic and slot."""

    cvar_fraction = 0.5
    penalty_coef = 10.0
    num_quantiles = M
    num_qvalue_nets = N

    def __init__(self, cost_bias=0.0, multiplier=1.0, q_cost_limit=1.0):
        self.cost_bias = cost_bias
        self._multiplier = torch.tensor(multiplier)
        self._q_cost_limit = torch.tensor(q_cost_limit)

    @property
    def multiplier(self):
        return self._multiplier

    @property
    def q_cost_limit(self):
        return self._q_cost_limit

    def critic_quantiles(self, tensordict, action=None, *, signal):
        value = action[..., 1] if signal == "reward" else action[..., 0] + self.cost_bias
        return value.unsqueeze(0).unsqueeze(-1).expand(N, *value.shape, M)


def test_any_object_with_the_critic_interface():
    # As test_cox_under_budget_moves_up_reward_and_down_cost, from a non-loss object:
    # v = g_r + λ g_c = e1 − e0 (λ = 1, Q_c = 0 < d = 1), s = ⟨g_m, v⟩_Σ < 0 → η_KL.
    actor = centred_actor()
    policy = COXExplorationModule(actor, HandCritics(), mode="cox", delta=0.5)
    loc, shifted, scale = policy.shifted_loc(obs_td())
    v = torch.tensor([-1.0, 1.0])
    eta = 0.5 / torch.sqrt((v**2 * scale**2).sum())
    torch.testing.assert_close(shifted, loc + eta * scale**2 * v)
    # Over the cap (Q_c = 2 ≥ 1) the cost gradient is weighted by λ + c·(2 − 1) = 11.
    policy = COXExplorationModule(actor, HandCritics(cost_bias=2.0), mode="optimistic",
                                  delta=0.5)
    loc, shifted, scale = policy.shifted_loc(obs_td())
    v = torch.tensor([-11.0, 1.0])
    torch.testing.assert_close(shifted, loc + 0.5 * scale**2 * v / (v**2 * scale**2).sum().sqrt())
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(obs_td((3,)))
    assert out["cox", "cap_violated"].all()


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "cox"},
        {"mode": "optimistic"},
        {"mode": "cox", "mgda": "always", "rising_step": "zero", "cost_lb_tail": "lower"},
        {"mode": "cox", "bounds_std": "sample", "reward_ub_spread": "per_slot",
         "cap_bound": "mean", "rectify": "alm", "reward_ub_fraction": 0.5},
        {"mode": "optimistic", "cost_lb_tail": "lower", "cost_lb_fraction": 0.25},
    ],
)
def test_hand_written_gradients_match_autograd(float64, kwargs):
    # Two layers of 16 ReLUs, random weights, states over and under the cap, big actions.
    actor, loss = _random_setup(cost_bias=0.3, q_cost_limit=0.5)
    fast = COXExplorationModule(actor, loss, delta=0.8, **kwargs)
    slow = COXExplorationModule(actor, AutogradCritics(loss), delta=0.8, **kwargs)
    assert fast._vjps is not None and slow._vjps is None
    td = TensorDict(observation=torch.randn(256, OBS) * 3, batch_size=[256])
    loc = fast.shifted_loc(td)[0]
    assert (loc.abs() > 1).any()  # some actions well inside tanh's flat part
    grads_fast, q_fast = fast._bound_gradients(td, loc)
    grads_slow, q_slow = slow._bound_gradients(td, loc)
    assert torch.equal(q_fast, q_slow)
    torch.testing.assert_close(torch.stack(list(grads_fast)), grads_slow, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(fast.shifted_loc(td), slow.shifted_loc(td), rtol=1e-10, atol=1e-12)


def test_policy_parameters_are_the_actors_only():
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="cox")
    actor_params = {id(p) for p in actor.parameters()}
    assert {id(p) for p in policy.parameters()} == actor_params
    assert set(policy.state_dict()) == {f"actor.{k}" for k in actor.state_dict()}
    assert sum(p.numel() for p in policy.parameters()) == sum(p.numel() for p in
                                                              actor.parameters())
    # Opting in registers the loss: its critics and λ travel with the policy's weights.
    registered = COXExplorationModule(actor, loss, mode="cox", register_critics=True)
    assert {id(p) for p in registered.parameters()} == actor_params | {
        id(p) for p in loss.parameters()}
    assert set(registered.state_dict()) == {f"actor.{k}" for k in actor.state_dict()} | {
        f"loss.{k}" for k in loss.state_dict()}  # λ and the critics included
    assert policy.loss is loss and registered.loss is loss


def test_exploration_follows_optimiser_steps_and_loaded_weights():
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    td = TensorDict(observation=torch.randn(8, OBS), batch_size=[8])
    reference = COXExplorationModule(actor, AutogradCritics(loss), mode="cox", delta=1.0)
    before = policy.shifted_loc(td)[1]
    critic_params = list(loss.qvalue_network_params.values(True, True)) + list(
        loss.cost_qvalue_network_params.values(True, True))
    optim = torch.optim.Adam(critic_params, lr=0.05)
    q = loss.critic_quantiles(td, torch.rand(8, ACT), signal="reward", detach_params=False)
    (-q.mean()).backward()
    optim.step()
    after = policy.shifted_loc(td)[1]
    assert not torch.allclose(before, after)
    torch.testing.assert_close(after, reference.shifted_loc(td)[1])
    other = _random_setup()[1]  # other critics, loaded in place
    for p in other.parameters():
        p.data.add_(torch.randn_like(p) * 0.1)
    loss.load_state_dict(other.state_dict())
    torch.testing.assert_close(policy.shifted_loc(td)[1], reference.shifted_loc(td)[1])


def test_hand_written_gradients_match_autograd_with_scaled_action_bounds(float64):
    # Action bounds other than [-1, 1]: the squash's slope includes (high − low) / 2.
    spec = Bounded(torch.tensor([-2.0, 0.0]), torch.tensor([0.5, 3.0]), (ACT,))
    loss = _random_loss(seed=3, spec=spec, q_cost_limit=0.5)
    actor = loss.actor_network
    fast = COXExplorationModule(actor, loss, mode="cox", delta=0.8)
    slow = COXExplorationModule(actor, AutogradCritics(loss), mode="cox", delta=0.8)
    td = TensorDict(observation=torch.randn(64, OBS) * 3, batch_size=[64])
    loc = fast.shifted_loc(td)[0]
    grads_fast, _ = fast._bound_gradients(td, loc)
    grads_slow, _ = slow._bound_gradients(td, loc)
    torch.testing.assert_close(torch.stack(list(grads_fast)), grads_slow, rtol=1e-10, atol=1e-12)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        action = fast(td.clone())["action"]
    assert ((action > spec.space.low) & (action < spec.space.high)).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("stop_when_rising", [False, True])
def test_lean_lemma2_step_is_adaptive_step_to_the_bit(dtype, stop_when_rising):
    # The shift's Lemma 2 step leaves out adaptive_step's guards; its numbers must be the same
    # bits, on every branch: zero directions, s = 0, s < 0, slack 0 / negative / positive,
    # δ = 0 and steps capped by r/s.
    gen = torch.Generator().manual_seed(5)
    v = torch.randn(64, 6, generator=gen).to(dtype)
    g_m = torch.randn(64, 6, generator=gen).to(dtype)
    var = torch.rand(64, 6, generator=gen).to(dtype) + 0.01
    slack = torch.randn(64, generator=gen).to(dtype)
    delta = torch.rand(64, generator=gen).to(dtype) * 2
    v[0] = 0.0  # no direction
    g_m[1] = 0.0  # s = 0
    slack[2:5] = 0.0
    delta[5] = 0.0
    g_m[6] = v[6] / var[6]  # s > 0 with a small slack: capped by r/s
    slack[6] = 1e-3
    eta, norm = lemma2_step_and_norm(v, g_m, var, slack, delta, stop_when_rising)
    expected = adaptive_step(v, g_m, var, slack, delta, stop_when_rising=stop_when_rising)
    assert eta.dtype == dtype and norm.dtype == dtype
    assert torch.equal(eta.view(torch.uint8), expected.view(torch.uint8))
    assert torch.equal(norm.view(torch.uint8), sigma_norm(v, var).view(torch.uint8))
    sign = (g_m * var * v).sum(-1)
    assert (sign > 0).any() and (sign < 0).any() and (eta == 0).any()
    if not stop_when_rising:
        assert 0 < eta[6] < delta[6] / norm[6]  # the r/s branch is taken


class EnsembleOwner(AutogradCritics):
    """Not a loss: the loss's critics behind the plain interface plus ``critic_ensembles``."""

    def __init__(self, loss, expose=True):
        super().__init__(loss)
        self._expose = expose

    def critic_ensembles(self):
        return self._loss.critic_ensembles() if self._expose else None


def test_hand_written_gradients_for_any_owner_of_critic_ensembles():
    # The hand-written VJP follows the critic protocol, not the loss's class: an object that
    # exposes its ensembles gets it, with the loss's own shift to the bit; one that returns
    # None (as a loss with deactivate_vmap=True does) gets autograd.
    actor, loss = _random_setup(cost_bias=0.3, q_cost_limit=0.5)
    td = TensorDict(observation=torch.randn(32, OBS) * 3, batch_size=[32])
    by_loss = COXExplorationModule(actor, loss, delta=0.8)
    owner = COXExplorationModule(actor, EnsembleOwner(loss), delta=0.8)
    closed = COXExplorationModule(actor, EnsembleOwner(loss, expose=False), delta=0.8)
    assert owner._vjps is not None and closed._vjps is None
    assert torch.equal(owner.shifted_loc(td)[1], by_loss.shifted_loc(td)[1])
    torch.testing.assert_close(closed.shifted_loc(td)[1], by_loss.shifted_loc(td)[1])
    looped = TQCCostLoss(actor, make_quantile_critic(OBS, ACT, M, num_cells=[16]),
                         make_quantile_critic(OBS, ACT, M, num_cells=[16]), q_cost_limit=0.5,
                         num_qvalue_nets=N, num_quantiles=M, top_quantiles_to_drop_per_net=1,
                         bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5,
                         deactivate_vmap=True)
    assert looped.critic_ensembles() is None
    assert COXExplorationModule(actor, looped)._vjps is None


# ------------------------------------------------------------------- device, dtype and inputs
def test_to_converts_the_loss_with_the_actor():
    # The actor's parameters are the loss's: converting the policy must not leave the loss
    # half converted (float64 actor, float32 critics), which made the shift fail on mixed
    # dtypes.
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="cox", delta=1.0)
    assert policy.to(torch.float64) is policy
    loss_tensors = [*loss.parameters(), *loss.buffers()]
    floats = {t.dtype for t in loss_tensors if t.is_floating_point()}
    assert floats == {torch.float64}
    assert {p.dtype for p in actor.parameters()} == {torch.float64}
    td = TensorDict(observation=torch.randn(5, OBS, dtype=torch.float64), batch_size=[5])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        out = policy(td)
    assert out["action"].dtype == torch.float64
    assert (out["cox", "shift_norm"] <= 1.0 + 1e-9).all()
    # Still the actor's parameters alone: converting the loss did not register it.
    assert {id(p) for p in policy.parameters()} == {id(p) for p in actor.parameters()}


def test_delta_key_is_an_optional_in_key():
    # Listed in in_keys (what selects inputs by in_keys, e.g. a captured CUDA graph, passes δ
    # on), read when present, the fixed delta when absent.
    actor, loss = _random_setup()
    policy = COXExplorationModule(actor, loss, mode="optimistic", delta=0.7)
    assert "cox_delta" in policy.in_keys and "observation" in policy.in_keys
    obs = torch.randn(3, OBS)
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        without = policy(TensorDict(observation=obs, batch_size=[3]))
        with_delta = policy(TensorDict(observation=obs, cox_delta=torch.full((3, 1), 0.2),
                                       batch_size=[3]))
    torch.testing.assert_close(without["cox", "shift_norm"], torch.full((3, 1), 0.7))
    torch.testing.assert_close(with_delta["cox", "shift_norm"], torch.full((3, 1), 0.2))
