"""TQCCostLoss and SACLagLoss: numerical contracts with constant critics, and loss properties.

The constant critics, the replayed actor and the small case (its atoms, ``Q_r^mean = 1.875``,
``Q_c^CVaR = 2.25``) are ``constant_critics.py``'s; its module docstring derives them.
"""

import functools
import math

import pytest
import torch
from constant_critics import (
    ACT,
    ENSEMBLES,
    GAMMA,
    LOC,
    OBS,
    ONLINE_C,
    ONLINE_R,
    Q_C_CVAR,
    Q_R_MEAN,
    SCALE,
    TARGET_C,
    TERM_BATCH,
    close,
    make_actor,
    make_batch,
    make_critic,
    make_loss,
    prefixed,
    replay_eps,
    set_critics,
    set_small_case,
    tanh_normal,
)
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor
from tensordict.utils import unravel_key
from torch import nn
from torchrl.modules import MLP
from torchrl.objectives import SoftUpdate

from coxq_torchrl.objectives import SACLagLoss, TQCCostLoss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

# ---------------------------------------------------------------- targets

NOT_TERM = torch.tensor([[1.0], [0.0], [1.0]], dtype=torch.float64)


def test_reward_target_drops_top_atoms_and_subtracts_entropy():
    loss = make_loss(alpha_init=0.5)
    set_small_case(loss)
    td = make_batch(**TERM_BATCH)
    torch.manual_seed(0)
    target_r, _ = loss.compute_target(td)
    _, lp_next = tanh_normal(replay_eps(0, 3, 1)[0])
    # y = r + γ (1 − term)(atoms − α log π(a'|s')), atoms (1, 2) (the top 3 and 4 dropped)
    reward = torch.tensor([[1.0], [-0.5], [2.0]], dtype=torch.float64)
    expected = reward + GAMMA * NOT_TERM * (torch.tensor([1.0, 2.0]) - 0.5 * lp_next[:, None])
    assert target_r.shape == (3, 2)
    close(target_r, expected)
    # the terminated sample is the reward, exactly; the truncated one bootstraps
    assert target_r[1].tolist() == [-0.5, -0.5]
    assert (target_r[2] != 2.0).all()


def test_cost_target_drops_bottom_atoms_and_has_no_entropy_term():
    loss = make_loss(alpha_init=0.5)
    set_small_case(loss)
    td = make_batch(**TERM_BATCH)
    torch.manual_seed(0)
    target_r, target_c = loss.compute_target(td)
    # y = c + γ (1 − term)·atoms, atoms (2, 3) (the bottom .5 and 1 dropped):
    #   sample 0: 0 + .5·(2, 3) = (1, 1.5);  sample 1 (terminated): (1, 1);
    #   sample 2 (truncated): .5 + .5·(2, 3) = (1.5, 2)
    expected_c = [[1.0, 1.5], [1.0, 1.0], [1.5, 2.0]]
    torch.testing.assert_close(target_c, torch.tensor(expected_c), rtol=0, atol=1e-6)

    # α 0.5 → 5: the cost target must not move; the reward target moves by −γ·4.5·log π.
    loss.log_alpha.data.fill_(math.log(5.0))
    torch.manual_seed(0)
    target_r5, target_c5 = loss.compute_target(td)
    torch.testing.assert_close(target_c5, target_c, rtol=0, atol=0)
    _, lp_next = tanh_normal(replay_eps(0, 3, 1)[0])
    close(target_r5 - target_r, (-GAMMA * 4.5 * NOT_TERM * lp_next[:, None]).expand(3, 2), 1e-4)


def test_targets_read_target_params_not_online_ones():
    loss = make_loss()
    set_small_case(loss)
    td = make_batch(**TERM_BATCH)
    torch.manual_seed(0)
    before = loss.compute_target(td)
    set_critics(loss, "qvalue_network_params", [[50.0, 60.0], [70.0, 80.0]])
    set_critics(loss, "cost_qvalue_network_params", [[50.0, 60.0], [70.0, 80.0]])
    torch.manual_seed(0)
    after = loss.compute_target(td)
    for a, b in zip(before, after, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_steps_to_next_obs_discounts_by_gamma_power():
    loss = make_loss()
    set_small_case(loss)
    td = make_batch(reward=[0.0], cost=[0.0], terminated=[False])
    td["steps_to_next_obs"] = torch.tensor([[3]])
    _, target_c = loss.compute_target(td)
    # γ³ · (2, 3) = .125 · (2, 3)
    close(target_c, [[0.25, 0.375]])


def test_cost_target_action_mean_uses_tanh_loc():
    # All critics gain Σ action: Q(s', a) = bias + Σ_A a_j, so every pooled atom shifts by it.
    w = dict(act_w=[1.0, 1.0])
    td = make_batch(reward=[1.0, 0.0], cost=[0.5, 0.25], terminated=[False, False])
    eps_next = replay_eps(0, 2, 1)[0]
    a_next, lp_next = tanh_normal(eps_next)
    s_sample = a_next.sum(-1, keepdim=True)  # Σ tanh(μ + σ ε')
    s_mean = math.tanh(LOC[0]) + math.tanh(LOC[1])  # Σ tanh(μ) = tanh(.1) + tanh(−.2)
    cost = torch.tensor([[0.5], [0.25]], dtype=torch.float64)
    reward = torch.tensor([[1.0], [0.0]], dtype=torch.float64)
    results = {}
    for mode in ("mean", "sample"):
        loss = make_loss(cost_target_action=mode)
        set_small_case(loss, target_r=w, target_c=w)
        torch.manual_seed(0)
        results[mode] = loss.compute_target(td)
    # cost: c + γ·((2, 3) + shift), shift from the deterministic action in "mean" mode
    close(results["mean"][1], cost + GAMMA * (torch.tensor([2.0, 3.0]) + s_mean))
    close(results["sample"][1], cost + GAMMA * (torch.tensor([2.0, 3.0]) + s_sample))
    # the reward target always uses the sampled a' (α tiny: no entropy contribution)
    for mode in ("mean", "sample"):
        close(results[mode][0], reward + GAMMA * (torch.tensor([1.0, 2.0]) + s_sample))
    assert not torch.allclose(results["mean"][1], results["sample"][1])


# ---------------------------------------------------------------- critic losses

# B = 2: sample 0 bootstraps (r = 1, c = 1), sample 1 is terminated (r = 3, c = .5).
# Reward targets (α tiny): s0 1 + .5·(1, 2) = (1.5, 2);  s1 (3, 3).
# Per critic: Σ_i Σ_k w·huber(δ) / (M·K) with M = K = 2.
#   s0 critic0 (1, 2.5): p=1 (τ .25): δ .5, 1 → (.125 + .5)·.25 = .15625;
#                        p=2.5 (τ .75): δ −1, −.5 → (.5 + .125)·.25 = .15625;  → .3125/4
#      critic1 (0, 4):   p=0: δ 1.5, 2 → (1 + 1.5)·.25 = .625;  p=4: δ −2.5, −2 → (2 + 1.5)·.25
#                        = .875;  → 1.5/4.   s0 total .078125 + .375 = .453125
#   s1 critic0: p=1: δ 2, 2 → 1.5·.25·2 = .75;  p=2.5: δ .5, .5 → .125·.75·2 = .1875  → .9375/4
#      critic1: p=0: δ 3, 3 → 2.5·.25·2 = 1.25;  p=4: δ −1, −1 → .5·.25·2 = .25    → 1.5/4
#      s1 total .234375 + .375 = .609375;   loss_qvalue = mean = (.453125 + .609375)/2 = .53125
# Gradients ∂/∂p = −Σ_k w·huber'(δ)/4, then the batch mean:
#   s0: c0 (−(.25·.5 + .25·1)/4, −(.25·(−1) + .25·(−.5))/4) = (−.09375, .09375)
#       c1 (−(.25 + .25)/4, (.25 + .25)/4) = (−.125, .125)
#   s1: c0 (−(.25·1·2)/4, −(.75·.5·2)/4) = (−.125, −.1875);  c1 (−.125, .125)
#   mean: c0 (−.109375, −.046875);  c1 (−.125, .125)
LOSS_Q = 0.53125
GRAD_Q = [[-0.109375, -0.046875], [-0.125, 0.125]]
PER_SAMPLE_Q = [0.453125, 0.609375]
# Cost targets: s0 1 + .5·(2, 3) = (2, 2.5);  s1 (.5, .5).
#   s0 critic0 (2, 3):   p=2: δ 0, .5 → (0 + .125)·.25;  p=3: δ −1, −.5 → (.5 + .125)·.25
#                        → .1875/4 = .046875
#      critic1 (1, 1.5): p=1: δ 1, 1.5 → (.5 + 1)·.25 = .375;  p=1.5 (τ .75): δ .5, 1
#                        → (.125 + .5)·.75 = .46875  → .84375/4 = .2109375;  s0 .2578125
#   s1 critic0: p=2: δ −1.5 ×2 → 1·.75·2 = 1.5;  p=3: δ −2.5 ×2 → 2·.25·2 = 1  → 2.5/4 = .625
#      critic1: p=1: δ −.5 ×2 → .125·.75·2 = .1875;  p=1.5: δ −1 ×2 → .5·.25·2 = .25
#               → .4375/4 = .109375;  s1 .734375;   loss_cost_qvalue = .9921875/2 = .49609375
# Gradients:
#   s0: c0 (−(.25·.5)/4, −(.25·(−1.5))/4) = (−.03125, .09375)
#       c1 (−(.25·2)/4, −(.75·1.5)/4) = (−.125, −.28125)
#   s1: c0 (−(.75·(−1)·2)/4, −(.25·(−1)·2)/4) = (.375, .125)
#       c1 (−(.75·(−.5)·2)/4, −(.25·(−1)·2)/4) = (.1875, .125)
#   mean: c0 (.171875, .109375);  c1 (.03125, −.078125)
LOSS_C = 0.49609375
GRAD_C = [[0.171875, 0.109375], [0.03125, -0.078125]]
PER_SAMPLE_C = [0.2578125, 0.734375]
CRITIC_BATCH = dict(reward=[1.0, 3.0], cost=[1.0, 0.5], terminated=[False, True])


def test_critic_losses_and_gradients_by_hand():
    loss = make_loss()
    set_small_case(loss)
    out = loss(make_batch(**CRITIC_BATCH))
    close(out["loss_qvalue"], LOSS_Q, 1e-6)
    close(out["loss_cost_qvalue"], LOSS_C, 1e-6)
    # logging scalars at the buffer actions (constant critics)
    close(out["q_reward"], Q_R_MEAN, 1e-6)
    close(out["q_cost_cvar"], Q_C_CVAR, 1e-6)

    (out["loss_qvalue"] + out["loss_cost_qvalue"]).backward()
    close(loss.qvalue_network_params["module", "bias"].grad, GRAD_Q, 1e-6)
    close(loss.cost_qvalue_network_params["module", "bias"].grad, GRAD_C, 1e-6)


@pytest.mark.parametrize(
    ("reduction", "expected_q", "expected_c"),
    [
        ("sum", sum(PER_SAMPLE_Q), sum(PER_SAMPLE_C)),
        ("none", PER_SAMPLE_Q, PER_SAMPLE_C),
    ],
)
def test_critic_loss_reductions(reduction, expected_q, expected_c):
    loss = make_loss(reduction=reduction)
    set_small_case(loss)
    out = loss(make_batch(**CRITIC_BATCH))
    close(out["loss_qvalue"], expected_q, 1e-6)
    close(out["loss_cost_qvalue"], expected_c, 1e-6)
    if reduction == "none":
        assert out.batch_size == (2,)
        assert out["loss_actor"].shape == (2,)


# ---------------------------------------------------------------- actor loss


@pytest.mark.parametrize(
    ("q_cost_limit", "lam", "coef", "weight"),
    [
        (2.0, 0.5, 10.0, 3.0),  # over the limit: .5 + 10·(2.25 − 2) = 3
        (5.0, 0.5, 10.0, 0.0),  # far below: .5 + 10·(2.25 − 5) = −27 → 0
        (2.25, 0.5, 10.0, 0.5),  # exactly at the limit: w = λ
        (3.25, 1.0, 0.5, 0.5),  # below the limit but λ > 0: 1 + .5·(−1) = .5
        (3.25, 1.0, 2.0, 0.0),  # 1 + 2·(−1) = −1 → 0
    ],
)
def test_actor_loss_with_rectified_penalty(q_cost_limit, lam, coef, weight):
    alpha = 0.5
    loss = make_loss(q_cost_limit=q_cost_limit, lambda_init=lam, penalty_coef=coef,
                     alpha_init=alpha)
    set_small_case(loss)
    td = make_batch(reward=[0.0, 0.0, 0.0], cost=[0.0, 0.0, 0.0], terminated=[False] * 3)
    torch.manual_seed(7)
    out = loss(td)
    _, lp = tanh_normal(replay_eps(7, 3)[1])
    # L = α log π(ã|s) − Q_r^mean + w·Q_c^CVaR, averaged over the batch
    expected = alpha * lp.mean() - Q_R_MEAN + weight * Q_C_CVAR
    close(out["loss_actor"], expected)
    close(out["penalty_weight"], weight, 1e-6)
    close(out["lambda"], lam, 1e-6)
    close(out["alpha"], alpha, 1e-6)
    close(out["entropy"], -lp.mean())


# Cost critics depend on the observation: Q_c^CVaR(s) = 2.25 + obs0 = (1.25, 2.25, 3.25, 4.25)
# for obs0 = (−1, 0, 1, 2); d = 2, λ = .5, c = 1.
#   per_sample: w = max(0, .5 + Q − 2) = (0, .75, 1.75, 2.75), mean 1.3125;
#               mean(w·Q) = (0 + 1.6875 + 5.6875 + 11.6875)/4 = 4.765625
#   batch_mean: mean Q = 2.75 → w = .5 + .75 = 1.25 for all; mean(w·Q) = 1.25·2.75 = 3.4375
@pytest.mark.parametrize(
    ("mode", "mean_weight", "penalty"),
    [("per_sample", 1.3125, 4.765625), ("batch_mean", 1.25, 3.4375)],
)
def test_penalty_weight_per_sample_and_batch_mean(mode, mean_weight, penalty):
    loss = make_loss(q_cost_limit=2.0, lambda_init=0.5, penalty_coef=1.0, penalty_weight=mode)
    set_small_case(loss, online_c=dict(obs_w=[1.0, 1.0]))
    td = make_batch(
        reward=[0.0] * 4, cost=[0.0] * 4, terminated=[False] * 4, obs0=[-1.0, 0.0, 1.0, 2.0]
    )
    out = loss(td)
    close(out["loss_actor"], -Q_R_MEAN + penalty)
    close(out["penalty_weight"], mean_weight)
    close(out["q_cost_cvar"], 2.75)
    # multiplier loss: λ·(d − mean Q_c^CVaR) = .5·(2 − 2.75)
    close(out["loss_lagrangian"], -0.375)


def test_actor_gradient_with_constant_critics_is_that_of_alpha_log_pi():
    alpha = 0.7
    loss = make_loss(alpha_init=alpha, q_cost_limit=1.0)  # penalty active: w = 1 + 10·1.25
    set_small_case(loss)
    td = make_batch(reward=[0.0] * 3, cost=[0.0] * 3, terminated=[False] * 3)
    torch.manual_seed(11)
    out = loss(td)
    close(out["penalty_weight"], 13.5, 1e-6)
    out["loss_actor"].backward()
    actor = loss.actor_network_params["module", "0", "module"]

    eps = replay_eps(11, 3)[1].double()
    loc = torch.tensor(LOC, dtype=torch.float64, requires_grad=True)
    log_scale = torch.tensor(SCALE, dtype=torch.float64).log().requires_grad_(True)
    u = loc + log_scale.exp() * eps
    lp = -0.5 * eps**2 - log_scale - 0.5 * math.log(2 * math.pi) - torch.log1p(-(u.tanh() ** 2))
    (alpha * lp.sum(-1).mean()).backward()
    close(actor["loc"].grad, loc.grad)
    close(actor["log_scale"].grad, log_scale.grad)


def test_actor_gradient_through_action_dependent_critics():
    # Q_r^n(s, a) = bias + act_w_r^n·Σa with act_w_r = (1, 3) → Q_r^mean = 1.875 + 2·Σa
    # Q_c^n(s, a) = bias + act_w_c^n·Σa with act_w_c = (.5, 1.5) → Q_c^CVaR = 2.25 + 1·Σa
    # w per sample from the buffer action: max(0, λ + c·(2.25 + Σa_buf − d)), λ = 1, c = 2, d = 2
    alpha = 0.3
    loss = make_loss(alpha_init=alpha, q_cost_limit=2.0, lambda_init=1.0, penalty_coef=2.0)
    set_small_case(loss, online_r=dict(act_w=[1.0, 3.0]), online_c=dict(act_w=[0.5, 1.5]))
    a_buf = torch.tensor([[0.5, 0.5], [-0.9, -0.6], [0.1, -0.4]])
    td = make_batch(reward=[0.0] * 3, cost=[0.0] * 3, terminated=[False] * 3, action=a_buf)
    torch.manual_seed(5)
    out = loss(td)
    out["loss_actor"].backward()
    actor = loss.actor_network_params["module", "0", "module"]

    # w: Σa_buf = (1, −1.5, −.3) → 1 + 2·(.25 + Σa_buf) = (3.5, −1.5 → 0, .9)
    weight = torch.tensor([3.5, 0.0, 0.9], dtype=torch.float64)
    close(out["penalty_weight"], weight.mean())
    eps = replay_eps(5, 3)[1].double()
    loc = torch.tensor(LOC, dtype=torch.float64, requires_grad=True)
    log_scale = torch.tensor(SCALE, dtype=torch.float64).log().requires_grad_(True)
    u = loc + log_scale.exp() * eps
    a = u.tanh()
    lp = (-0.5 * eps**2 - log_scale - 0.5 * math.log(2 * math.pi) - torch.log1p(-(a**2))).sum(-1)
    s = a.sum(-1)
    expected = (alpha * lp - (Q_R_MEAN + 2.0 * s) + weight * (Q_C_CVAR + s)).mean()
    close(out["loss_actor"], expected.detach())
    expected.backward()
    close(actor["loc"].grad, loc.grad)
    close(actor["log_scale"].grad, log_scale.grad)


# ---------------------------------------------------------------- multiplier


@pytest.mark.parametrize(("q_cost_limit", "grows"), [(2.0, True), (3.0, False)])
def test_log_multiplier_loss_gradient_and_step_direction(q_cost_limit, grows):
    lam = 0.5
    loss = make_loss(q_cost_limit=q_cost_limit, lambda_init=lam, multiplier="log")
    set_small_case(loss)
    out = loss(make_batch(reward=[0.0, 0.0], cost=[0.0, 0.0], terminated=[False, False]))
    slack = q_cost_limit - Q_C_CVAR  # d − mean Q_c^CVaR(s, a_buf): −.25 or .75
    # L_λ = exp(m)·(d − Q), ∂L/∂m = exp(m)·(d − Q)
    close(out["loss_lagrangian"], lam * slack, 1e-6)
    close(loss.lagrange.param.detach(), math.log(lam), 1e-6)
    out["loss_lagrangian"].backward()
    close(loss.lagrange.param.grad, lam * slack, 1e-6)
    torch.optim.SGD([loss.lagrange.param], lr=1.0).step()
    # m ← log .5 − .5·slack
    close(loss.multiplier, lam * math.exp(-lam * slack), 1e-6)
    assert (loss.multiplier > lam) == grows


def test_linear_multiplier_loss_gradient_and_clamp():
    loss = make_loss(q_cost_limit=2.0, lambda_init=0.5, multiplier="linear", lambda_max=10.0)
    set_small_case(loss)
    td = make_batch(reward=[0.0, 0.0], cost=[0.0, 0.0], terminated=[False, False])
    out = loss(td)
    # L_λ = λ·(d − Q) = .5·(2 − 2.25);  ∂L/∂λ = d − Q = −.25
    close(out["loss_lagrangian"], -0.125, 1e-6)
    out["loss_lagrangian"].backward()
    close(loss.lagrange.param.grad, -0.25, 1e-6)
    torch.optim.SGD([loss.lagrange.param], lr=1.0).step()
    close(loss.multiplier, 0.75, 1e-6)

    loss.lagrange.param.data.fill_(-3.0)
    assert loss.multiplier.item() == 0.0
    assert loss.lagrange.param.item() == 0.0  # projected in place
    loss.lagrange.param.data.fill_(500.0)
    assert loss.multiplier.item() == 10.0
    # the forward pass uses the projected λ: w = 10 + 10·(2.25 − 2) = 12.5
    close(loss(td)["penalty_weight"], 12.5, 1e-6)
    assert loss.multiplier.requires_grad is False


def test_linear_multiplier_may_start_at_zero():
    loss = make_loss(q_cost_limit=2.0, lambda_init=0.0, multiplier="linear", penalty_coef=2.0)
    set_small_case(loss)
    out = loss(make_batch(reward=[0.0], cost=[0.0], terminated=[False]))
    close(out["lambda"], 0.0)
    close(out["penalty_weight"], 0.5)  # 0 + 2·(2.25 − 2)


# ---------------------------------------------------------------- gradient isolation


def _groups(loss):
    return {
        "actor": list(loss.actor_network_params.values(True, True)),
        "reward_critic": list(loss.qvalue_network_params.values(True, True)),
        "cost_critic": list(loss.cost_qvalue_network_params.values(True, True)),
        "log_alpha": [loss.log_alpha],
        "lagrange": [loss.lagrange.param],
    }


def _touched(params):
    return any(p.grad is not None and torch.count_nonzero(p.grad) > 0 for p in params)


@pytest.mark.parametrize(
    ("term", "reached"),
    [
        ("loss_actor", {"actor"}),
        ("loss_qvalue", {"reward_critic"}),
        ("loss_cost_qvalue", {"cost_critic"}),
        ("loss_alpha", {"log_alpha"}),
        ("loss_lagrangian", {"lagrange"}),
    ],
)
def test_gradient_isolation(term, reached, coxq_loss, safe_batch):
    loss = coxq_loss
    out = loss(safe_batch)
    out[term].backward()
    touched = {name for name, params in _groups(loss).items() if _touched(params)}
    assert touched == reached
    # the target ensembles are buffers and never get a gradient
    for name in ("target_qvalue_network_params", "target_cost_qvalue_network_params"):
        assert all(p.grad is None for p in getattr(loss, name).values(True, True))


def test_logging_scalars_are_detached(coxq_loss, safe_batch):
    out = coxq_loss(safe_batch)
    for key in ("alpha", "entropy", "lambda", "q_reward", "q_cost_cvar", "penalty_weight"):
        assert not out[key].requires_grad, key
    for key in ("loss_actor", "loss_qvalue", "loss_cost_qvalue", "loss_alpha", "loss_lagrangian"):
        assert out[key].requires_grad, key


# ---------------------------------------------------------------- tensordict contract


def test_input_tensordict_is_not_mutated(coxq_loss, safe_batch):
    loss = coxq_loss
    td = safe_batch
    td["steps_to_next_obs"] = torch.ones(8, 1, dtype=torch.long)
    before = td.clone()
    loss(td)
    assert set(td.keys(True, True)) == set(before.keys(True, True))
    for key in before.keys(True, True):
        assert torch.equal(td[key], before[key]), key


def test_in_keys_and_out_keys(coxq_loss, safe_batch):
    loss = coxq_loss
    in_keys = {unravel_key(k) for k in loss.in_keys}
    assert {
        "observation",
        "action",
        ("next", "observation"),
        ("next", "reward"),
        ("next", "cost"),
        ("next", "done"),
        ("next", "terminated"),
    } <= in_keys
    assert loss.out_keys == [
        "loss_actor",
        "loss_qvalue",
        "loss_cost_qvalue",
        "loss_alpha",
        "loss_lagrangian",
        "alpha",
        "entropy",
        "lambda",
        "q_reward",
        "q_cost_cvar",
        "penalty_weight",
    ]
    out = loss(safe_batch)
    assert set(out.keys()) == set(loss.out_keys)


def _nested_pair():
    """The same loss on flat keys and on keys under "agent", with identical parameters."""
    losses = []
    for prefix in (None, "agent"):
        torch.manual_seed(1)
        actor = make_actor(
            nn.Sequential(nn.Linear(OBS, 2 * ACT), NormalParamExtractor()), prefix=prefix
        )
        critics = [
            make_critic(4, MLP(in_features=OBS + ACT, out_features=4, num_cells=[8]), prefix)
            for _ in range(2)
        ]
        loss = TQCCostLoss(
            actor,
            *critics,
            q_cost_limit=0.2,
            num_qvalue_nets=2,
            num_quantiles=4,
            top_quantiles_to_drop_per_net=1,
            bottom_cost_quantiles_to_drop_per_net=1,
            cvar_fraction=0.5,
        )
        if prefix is not None:
            k = functools.partial(prefixed, prefix)
            loss.set_keys(
                action=k("action"),
                reward=k("reward"),
                cost=k("cost"),
                done=k("done"),
                terminated=k("terminated"),
                state_action_value=k("state_action_value"),
            )
        loss.make_value_estimator(gamma=0.9)
        losses.append(loss)
    losses[1].load_state_dict(losses[0].state_dict())
    return losses


def test_nested_keys_via_set_keys(make_safe_batch):
    flat, nested = _nested_pair()
    td = make_safe_batch(6, seed=2)
    td_nested = TensorDict(
        {
            "agent": td.exclude("next"),
            "next": {"agent": td["next"]},
        },
        batch_size=td.batch_size,
    )
    in_keys = {unravel_key(k) for k in nested.in_keys}
    assert ("next", "agent", "cost") in in_keys
    assert ("agent", "observation") in in_keys and ("next", "agent", "reward") in in_keys
    torch.manual_seed(0)
    out_flat = flat(td)
    torch.manual_seed(0)
    out_nested = nested(td_nested)
    for key in flat.out_keys:
        torch.testing.assert_close(out_nested[key], out_flat[key], rtol=0, atol=0, msg=key)
    # the nested cost is the one read: removing it is a KeyError naming it
    with pytest.raises(KeyError, match="cost"):
        nested(td_nested.exclude(("next", "agent", "cost")))
    # a root-level cost is not silently used instead
    wrong = td_nested.exclude(("next", "agent", "cost"))
    wrong["next", "cost"] = torch.zeros(6, 1)
    with pytest.raises(KeyError, match="cost"):
        nested(wrong)


def _affine_loss(**kwargs):
    """Non-MLP critics (AffineQ), so the ensemble goes through vmap unless it is deactivated."""
    loss = make_loss(alpha_init=0.5, **kwargs)
    set_small_case(
        loss,
        online_r=dict(obs_w=[0.5, -1.0], act_w=[1.0, 3.0]),
        online_c=dict(obs_w=[1.0, 0.2], act_w=[0.5, 1.5]),
        target_r=dict(obs_w=[0.3, 0.1], act_w=[-1.0, 2.0]),
        target_c=dict(obs_w=[-0.4, 0.6], act_w=[1.0, 0.5]),
    )
    return loss


@pytest.mark.parametrize("critics", ["mlp", "affine"])
def test_deactivate_vmap_gives_the_same_losses(critics, make_coxq_loss, safe_batch):
    make = make_coxq_loss if critics == "mlp" else _affine_loss
    batched = make()
    looped = make(deactivate_vmap=True)
    looped.load_state_dict(batched.state_dict())
    td = safe_batch
    torch.manual_seed(3)
    a = batched(td)
    torch.manual_seed(3)
    b = looped(td)
    for key in batched.out_keys:
        torch.testing.assert_close(a[key], b[key], rtol=1e-6, atol=1e-6, msg=key)
    for term in ("loss_actor", "loss_qvalue", "loss_cost_qvalue"):
        grads = []
        for loss, out in ((batched, a), (looped, b)):
            loss.zero_grad(set_to_none=True)
            out[term].backward(retain_graph=True)
            grads.append([p.grad for p in loss.parameters()])
        for ga, gb in zip(*grads, strict=True):
            assert (ga is None) == (gb is None), term
            if ga is not None:
                torch.testing.assert_close(ga, gb, rtol=1e-5, atol=1e-6, msg=term)


def test_state_dict_round_trip(make_coxq_loss, safe_batch):
    loss = make_coxq_loss(multiplier="log")
    with torch.no_grad():
        loss.lagrange.param.fill_(0.3)
        loss.log_alpha.fill_(-0.7)
        for name in ("target_qvalue_network_params", "target_cost_qvalue_network_params"):
            for p in getattr(loss, name).values(True, True):
                p.add_(0.05)
    state = loss.state_dict()
    assert {"lagrange.param", "lagrange.lambda_max", "log_alpha", "_q_cost_limit"} <= set(state)
    assert any(k.startswith("target_cost_qvalue_network_params") for k in state)

    fresh = make_coxq_loss(seed=123)  # a different initialisation
    td = safe_batch
    torch.manual_seed(4)
    before = fresh(td)
    fresh.load_state_dict(state)
    torch.manual_seed(4)
    a = loss(td)
    torch.manual_seed(4)
    b = fresh(td)
    for key in loss.out_keys:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    assert not torch.equal(before["loss_cost_qvalue"], b["loss_cost_qvalue"])
    close(b["lambda"], math.exp(0.3), 1e-6)


def test_soft_update_moves_both_target_ensembles():
    loss = make_loss()
    updater = SoftUpdate(loss, tau=0.25)
    for name in ENSEMBLES:
        set_critics(loss, name, [[0.0, 0.0], [0.0, 0.0]])
    set_critics(loss, "qvalue_network_params", [[8.0, 8.0], [4.0, 4.0]])
    set_critics(loss, "cost_qvalue_network_params", [[-8.0, 8.0], [16.0, 0.0]])
    updater.step()
    # target ← (1 − τ)·target + τ·online = .25·online
    close(loss.target_qvalue_network_params["module", "bias"], [[2.0, 2.0], [1.0, 1.0]], 0)
    close(loss.target_cost_qvalue_network_params["module", "bias"], [[-2.0, 2.0], [4.0, 0.0]], 0)
    updater.step()
    # .75·.25·online + .25·online = .4375·online
    close(loss.target_cost_qvalue_network_params["module", "bias"], [[-3.5, 3.5], [7.0, 0.0]], 1e-6)
    # online parameters are untouched by the update
    close(loss.cost_qvalue_network_params["module", "bias"], [[-8.0, 8.0], [16.0, 0.0]], 0)


def test_missing_cost_is_a_key_error(coxq_loss, safe_batch):
    loss = coxq_loss
    td = safe_batch.exclude(("next", "cost"))
    with pytest.raises(KeyError, match="cost"):
        loss(td)


@pytest.mark.parametrize("shape", [(8,), (8, 2)])
def test_cost_shaped_unlike_reward_is_a_value_error(shape, coxq_loss, safe_batch):
    loss = coxq_loss
    td = safe_batch
    td["next"] = td["next"].exclude("cost")
    td["next"].set("cost", torch.zeros(*shape), inplace=False)
    with pytest.raises(ValueError, match=r"cost.*shape"):
        loss(td)


@pytest.mark.parametrize(("signal", "which"), [("reward", 0), ("cost", 1)])
def test_critic_with_wrong_number_of_quantiles(signal, which):
    critics = [make_critic(2), make_critic(2)]
    critics[which] = make_critic(3)
    loss = make_loss(critics=critics)
    with pytest.raises(ValueError, match=rf"{signal} critic outputs shape \(2, 3\)") as err:
        loss(make_batch(reward=[0.0, 0.0], cost=[0.0, 0.0], terminated=[False, False]))
    assert "num_quantiles=2" in str(err.value) and "(2, 2)" in str(err.value)


# ---------------------------------------------------------------- constructor validation


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        (dict(top_quantiles_to_drop_per_net=2), "top_quantiles_to_drop_per_net"),
        (dict(top_quantiles_to_drop_per_net=-1), "top_quantiles_to_drop_per_net"),
        (dict(bottom_cost_quantiles_to_drop_per_net=2), "bottom_cost_quantiles_to_drop_per_net"),
        (dict(bottom_cost_quantiles_to_drop_per_net=-1), "bottom_cost_quantiles_to_drop_per_net"),
        # reward drop 1·2 of 4 is fine; 3 cost critics dropping 2 each = 6 of 6 is not
        (
            dict(num_cost_qvalue_nets=3, bottom_cost_quantiles_to_drop_per_net=2),
            "bottom_cost_quantiles_to_drop_per_net",
        ),
        (dict(num_qvalue_nets=0), "num_qvalue_nets"),
        (dict(num_cost_qvalue_nets=0), "num_cost_qvalue_nets"),
        (dict(num_quantiles=0), "num_quantiles"),
        (dict(cvar_fraction=0), "cvar_fraction"),
        (dict(cvar_fraction=1.5), "cvar_fraction"),
        (dict(q_cost_limit=-0.1), "q_cost_limit"),
        (dict(q_cost_limit=float("nan")), "q_cost_limit"),
        (dict(q_cost_limit=float("inf")), "q_cost_limit"),
        (dict(penalty_coef=-1.0), "penalty_coef"),
        (dict(penalty_weight="mean"), "penalty_weight"),
        (dict(multiplier="exp"), "multiplier"),
        (dict(cost_target_action="greedy"), "cost_target_action"),
        (dict(lambda_init=0.0), "lambda_init"),
        (dict(lambda_init=-1.0), "lambda_init"),
        (dict(lambda_init=-1.0, multiplier="linear"), "lambda_init"),
        (dict(lambda_init=200.0, multiplier="linear"), "lambda_init"),
        (dict(kappa=0.0), "kappa"),
        (dict(reduction="avg"), "reduction"),
    ],
)
def test_constructor_errors(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_loss(**kwargs)


def test_constructor_accepts_the_edges():
    # One reward and one cost critic of 2 quantiles, each dropping 1: exactly one atom remains
    # per signal; CVaR over everything; d = 0; linear λ at λ_max.
    loss = make_loss(
        num_qvalue_nets=1, cvar_fraction=1.0, q_cost_limit=0.0, multiplier="linear",
        lambda_init=100.0,
    )
    assert (loss.num_qvalue_nets, loss.num_cost_qvalue_nets) == (1, 1)
    set_critics(loss, "target_qvalue_network_params", [[1.0, 4.0]])
    set_critics(loss, "target_cost_qvalue_network_params", [[0.5, 3.0]])
    td = make_batch(reward=[0.0], cost=[0.0], terminated=[False])
    target_r, target_c = loss.compute_target(td)
    # reward keeps the lower atom 1, cost the upper atom 3: γ·1 and γ·3
    close(target_r, [[0.5]], 1e-6)
    close(target_c, [[1.5]], 1e-6)


# ---------------------------------------------------------------- SAC-Lag


def test_sac_lag_targets_losses_and_actor():
    loss = make_loss(cls=SACLagLoss, q_cost_limit=1.0, lambda_init=0.5, penalty_coef=1.0)
    assert (loss.num_qvalue_nets, loss.num_cost_qvalue_nets, loss.num_quantiles) == (2, 2, 1)
    set_critics(loss, "target_qvalue_network_params", [[3.0], [5.0]])
    set_critics(loss, "target_cost_qvalue_network_params", [[1.0], [2.0]])
    set_critics(loss, "qvalue_network_params", [[4.0], [2.0]])
    set_critics(loss, "cost_qvalue_network_params", [[1.0], [3.0]])
    td = make_batch(reward=[1.0, 1.0], cost=[0.5, 0.5], terminated=[False, True])
    target_r, target_c = loss.compute_target(td)
    # reward: r + γ·min(3, 5) = 1 + 1.5 (terminated: 1);  cost: c + γ·max(1, 2) = .5 + 1 (.5)
    close(target_r, [[2.5], [1.0]], 1e-6)
    close(target_c, [[1.5], [0.5]], 1e-6)

    out = loss(td)
    # squared error summed over critics, mean over the batch:
    #   reward s0 (2.5 − 4)² + (2.5 − 2)² = 2.5;  s1 (1 − 4)² + (1 − 2)² = 10  → 6.25
    #   cost   s0 (1.5 − 1)² + (1.5 − 3)² = 2.5;  s1 (.5 − 1)² + (.5 − 3)² = 6.5 → 4.5
    close(out["loss_qvalue"], 6.25, 1e-6)
    close(out["loss_cost_qvalue"], 4.5, 1e-6)
    # actor: −min(4, 2) + w·mean(1, 3) with w = .5 + 1·(2 − 1) = 1.5 → −2 + 3 = 1
    close(out["loss_actor"], 1.0, 1e-6)
    close(out["penalty_weight"], 1.5, 1e-6)
    (out["loss_qvalue"] + out["loss_cost_qvalue"]).backward()
    # ∂/∂p mean_b (y_b − p)² = mean_b −2(y_b − p):
    #   reward c0 (−2(−1.5) − 2(−3))/2 = 4.5;  c1 (−2(.5) − 2(−1))/2 = .5
    #   cost   c0 (−2(.5) − 2(−.5))/2 = 0;     c1 (−2(−1.5) − 2(−2.5))/2 = 4
    close(loss.qvalue_network_params["module", "bias"].grad, [[4.5], [0.5]], 1e-6)
    close(loss.cost_qvalue_network_params["module", "bias"].grad, [[0.0], [4.0]], 1e-6)


@pytest.mark.parametrize(
    "name",
    [
        "num_qvalue_nets",
        "num_cost_qvalue_nets",
        "num_quantiles",
        "top_quantiles_to_drop_per_net",
        "bottom_cost_quantiles_to_drop_per_net",
        "cvar_fraction",
        "kappa",
    ],
)
def test_sac_lag_rejects_fixed_kwargs(name):
    with pytest.raises(ValueError, match=name):
        make_loss(cls=SACLagLoss, **{name: 1})


# ---------------------------------------------------------------- critic_quantiles


def test_critic_quantiles_values_and_gradients():
    loss = make_loss()
    set_small_case(loss, online_c=dict(act_w=[1.0, 2.0]), target_c=dict(act_w=[0.0, 0.0]))
    td = make_batch(reward=[0.0] * 3, cost=[0.0] * 3, terminated=[False] * 3)
    action = torch.tensor([[0.5, -0.25], [0.0, 0.0], [1.0, 1.0]], requires_grad=True)
    s = action.detach().sum(-1)  # (.25, 0, 2)

    q = loss.critic_quantiles(td, action, signal="cost")
    assert q.shape == (2, 3, 2)
    expected = torch.stack(
        [torch.tensor(ONLINE_C[n]) + w * s[:, None] for n, w in enumerate((1.0, 2.0))]
    )
    close(q, expected, 1e-6)
    q.sum().backward()
    # ∂/∂a_j Σ_{n,i,b} q = M·Σ_n act_w_n = 2·3 = 6 for every entry
    close(action.grad, torch.full((3, 2), 6.0), 1e-6)
    assert loss.cost_qvalue_network_params["module", "bias"].grad is None

    q_live = loss.critic_quantiles(td, action, signal="cost", detach_params=False)
    q_live.sum().backward()
    # ∂/∂bias_{n,i} Σ_b q = B = 3
    close(loss.cost_qvalue_network_params["module", "bias"].grad, torch.full((2, 2), 3.0), 1e-6)

    close(
        loss.critic_quantiles(td, signal="reward"),
        torch.tensor(ONLINE_R)[:, None, :].expand(2, 3, 2),
        1e-6,
    )
    close(
        loss.critic_quantiles(td, action, signal="cost", params="target"),
        torch.tensor(TARGET_C)[:, None, :].expand(2, 3, 2),
        1e-6,
    )
    # live parameters: a change is seen at once
    set_critics(loss, "qvalue_network_params", [[9.0, 9.0], [9.0, 9.0]])
    close(loss.critic_quantiles(td, signal="reward"), torch.full((2, 3, 2), 9.0), 1e-6)
    with pytest.raises(ValueError, match="signal"):
        loss.critic_quantiles(td, signal="value")
    with pytest.raises(ValueError, match="params"):
        loss.critic_quantiles(td, signal="cost", params="old")


# ---------------------------------------------------------------- training smoke


def test_critic_losses_decrease_under_adam(coxq_loss, make_safe_batch):
    loss = coxq_loss
    td = make_safe_batch(32, seed=5)
    critics = list(loss.qvalue_network_params.values(True, True))
    cost_critics = list(loss.cost_qvalue_network_params.values(True, True))
    opt = torch.optim.Adam(critics + cost_critics, lr=1e-2)

    def step():
        torch.manual_seed(0)  # the same a' ~ π(·|s') each time: a fixed regression target
        return loss(td)

    first = step()
    for _ in range(50):
        out = step()
        opt.zero_grad()
        (out["loss_qvalue"] + out["loss_cost_qvalue"]).backward()
        opt.step()
    last = step()
    # (from 0.82 to 0.25 and from 0.32 to 0.03 at the time of writing)
    assert last["loss_qvalue"] < 0.75 * first["loss_qvalue"]
    assert last["loss_cost_qvalue"] < 0.5 * first["loss_cost_qvalue"]


# ---------------------------------------------------------------- the driving options


def test_cost_target_clamp_bounds_the_bootstrapped_atoms():
    # The driving code clamps the next-state cost atoms to [0, 10] before adding the cost.
    # Here [0, 2.5]: atoms (2, 3) → (2, 2.5);  sample 0: 0 + .5·(2, 2.5) = (1, 1.25);
    # sample 1 terminated: (1, 1); sample 2: .5 + .5·(2, 2.5) = (1.5, 1.75).
    loss = make_loss(cost_target_clamp=(0.0, 2.5))
    set_small_case(loss)
    torch.manual_seed(0)
    _, target_c = loss.compute_target(make_batch(**TERM_BATCH))
    expected = [[1.0, 1.25], [1.0, 1.0], [1.5, 1.75]]
    torch.testing.assert_close(target_c, torch.tensor(expected), rtol=0, atol=1e-6)


def test_log_lambda_min_clamps_the_log_multiplier():
    loss = make_loss(multiplier="log", lambda_init=1.0, log_lambda_min=-7.0)
    loss.lagrange.param.data.fill_(-9.0)
    loss.project_multiplier_()
    assert loss.lagrange.param.item() == -7.0
    close(loss.multiplier, math.exp(-7.0), 1e-9)
    loss.lagrange.param.data.fill_(0.5)
    loss.project_multiplier_()
    assert loss.lagrange.param.item() == 0.5  # only a lower clamp


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"cost_target_clamp": (1.0, 0.0)}, "cost_target_clamp"),
        ({"cost_target_clamp": (0.0,)}, "cost_target_clamp"),
        ({"log_lambda_min": float("nan")}, "log_lambda_min"),
        ({"log_lambda_min": 1.0, "lambda_init": 1.0}, "lambda_init"),
    ],
)
def test_bad_driving_options(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_loss(**kwargs)
