"""CALLoss: numerical contracts with constant critics (CAL, Wu et al. 2024).

Same fixtures as the TQCCostLoss tests, from ``constant_critics.py`` (constant ``AffineQ``
critics written straight into the ensembles, a TanhNormal actor over fixed parameters whose
draws are replayed from the seed: next-state action first, current action second). The small
case, γ = 0.5:

* target reward critics (3, 5): min 3;  online reward critics (4, 2): min 2
* target cost critics (2, 0, 4);  online cost critics (1, 2, 3): mean 2, sample std 1,
  so with k = 0.5 the upper confidence bound is Q_c^UCB = 2.5 (population std would give 2.41)
"""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from constant_critics import (
    GAMMA,
    TERM_BATCH,
    TINY_ALPHA,
    close,
    make_actor,
    make_batch,
    make_critic,
    replay_eps,
    set_critics,
    tanh_normal,
)
from torchrl.objectives import SoftUpdate
from toy_run import compose_config

from coxq_torchrl.configs.validation import ConfigError, validate_config
from coxq_torchrl.envs import make_env
from coxq_torchrl.objectives import CALLoss, cost_upper_bound
from coxq_torchrl.trainers import builders

pytestmark = [
    pytest.mark.filterwarnings("ignore:No target network updater"),
    pytest.mark.filterwarnings("ignore:Updated already initialized"),
]


def make_cal(**kwargs):
    options = dict(q_cost_limit=2.0, num_cost_qvalue_nets=3, ucb_k=0.5, penalty_coef=1.0,
                   lambda_init=0.5, fixed_alpha=True, alpha_init=TINY_ALPHA)
    options.update(kwargs)
    loss = CALLoss(make_actor(), make_critic(1), make_critic(1), **options)
    loss.make_value_estimator(gamma=GAMMA)
    n = loss.num_cost_qvalue_nets
    set_critics(loss, "target_qvalue_network_params", [[3.0], [5.0]])
    set_critics(loss, "qvalue_network_params", [[4.0], [2.0]])
    set_critics(loss, "target_cost_qvalue_network_params", [[2.0], [0.0], [4.0]][:n])
    set_critics(loss, "cost_qvalue_network_params", [[1.0], [2.0], [3.0]][:n])
    return loss


def test_cost_upper_bound_uses_the_sample_std():
    q = torch.tensor([1.0, 2.0, 3.0]).reshape(3, 1, 1)
    close(cost_upper_bound(q, 0.5), [2.5])  # 2 + 0.5 · 1
    close(cost_upper_bound(q, 0.0), [2.0])
    # a single critic has no spread (CAL's code sets the std to 0 there)
    close(cost_upper_bound(q[:1], 10.0), [1.0])
    # per sample: critics (0, 4) and (2, 2) → 2 + 2·√8 and 2
    q2 = torch.tensor([[[0.0], [2.0]], [[4.0], [2.0]]])
    close(cost_upper_bound(q2, 2.0), [2 + 2 * math.sqrt(8), 2.0])


def test_reward_target_is_the_clipped_double_q():
    loss = make_cal(alpha_init=0.5)
    torch.manual_seed(0)
    target_r, _ = loss.compute_target(make_batch(**TERM_BATCH))
    _, lp_next = tanh_normal(replay_eps(0, 3, 1)[0])
    # y = r + γ (1 − term)(min(3, 5) − α log π(a'|s'))
    not_term = torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)
    expected = torch.tensor([1.0, -0.5, 2.0], dtype=torch.float64) + GAMMA * not_term * (
        3.0 - 0.5 * lp_next
    )
    close(target_r.squeeze(-1), expected)


def test_each_cost_critic_regresses_its_own_target_critic():
    loss = make_cal()
    _, target_c = loss.compute_target(make_batch(**TERM_BATCH))
    assert target_c.shape == (3, 3, 1)  # (E, B, 1): one target per critic, no pooling
    # y_j = c + γ (1 − term) Q̄_c,j with Q̄_c = (2, 0, 4); no entropy term
    close(target_c[:, 0, 0], [0.0 + 1.0, 0.0, 0.0 + 2.0])
    close(target_c[:, 1, 0], [1.0, 1.0, 1.0])  # terminated: the cost only
    close(target_c[:, 2, 0], [0.5 + 1.0, 0.5, 0.5 + 2.0])  # truncated: bootstraps


def test_critic_losses_and_gradients_by_hand():
    loss = make_cal()
    out = loss(make_batch(**TERM_BATCH))
    # reward: y ≈ (2.5, −.5, 3.5) against critics (4, 2), squared errors summed over critics:
    #   (2.25 + .25, 20.25 + 6.25, .25 + 2.25) → mean 10.5
    close(out["loss_qvalue"], 10.5, 1e-5)
    # cost: y − q per critic (q = 1, 2, 3) is s0 (0, −2, −1), s1 (0, −1, −2), s2 (.5, −1.5, −.5)
    #   mean over critics 5/3, 5/3, 11/12 → mean over the batch 17/12
    close(out["loss_cost_qvalue"], 17 / 12, 1e-6)
    out["loss_cost_qvalue"].backward()
    # ∂/∂q_j = mean_b −2 (y_bj − q_j) / E: (−2·.5/9, −2·(−4.5)/9, −2·(−3.5)/9)
    grad = loss.cost_qvalue_network_params["module", "bias"].grad
    close(grad, [[-1 / 9], [1.0], [7 / 9]], 1e-6)


@pytest.mark.parametrize(
    ("q_cost_limit", "lam", "coef", "weight"),
    [
        (2.0, 0.5, 1.0, 1.0),  # over: .5 + 1·(2.5 − 2)
        (2.0, 0.5, 10.0, 5.5),  # .5 + 10·.5
        (2.5, 0.5, 10.0, 0.5),  # at the limit: w = λ
        (5.0, 0.5, 1.0, 0.0),  # far below: CAL's rectification clamps c·(d − Q) at λ → 0
        (3.0, 1.0, 1.0, 0.5),  # below but λ > 0: 1 + 1·(−.5)
    ],
)
def test_actor_loss_with_the_augmented_lagrangian(q_cost_limit, lam, coef, weight):
    alpha = 0.5
    loss = make_cal(q_cost_limit=q_cost_limit, lambda_init=lam, penalty_coef=coef, alpha_init=alpha)
    td = make_batch(reward=[0.0] * 3, cost=[0.0] * 3, terminated=[False] * 3)
    torch.manual_seed(7)
    out = loss(td)
    _, lp = tanh_normal(replay_eps(7, 3)[1])
    # L = α log π(ã|s) − min(4, 2) + w · Q_c^UCB(s, ã), Q_c^UCB = 2.5 (constant critics)
    close(out["loss_actor"], alpha * lp.mean() - 2.0 + weight * 2.5)
    close(out["penalty_weight"], weight, 1e-6)
    close(out["lambda"], lam, 1e-6)
    close(out["q_cost_cvar"], 2.5, 1e-6)  # the constraint's cost value: the UCB
    # multiplier loss λ·(d − Q_c^UCB(s, a))
    close(out["loss_lagrangian"], lam * (q_cost_limit - 2.5), 1e-6)


def test_penalty_weight_is_the_batch_mean_by_default():
    # cost critics depend on obs0 = (−1, 0, 1, 2): UCB(s) = 2.5 + obs0, batch mean 3
    loss = make_cal()
    set_critics(loss, "cost_qvalue_network_params", [[1.0], [2.0], [3.0]], obs_w=[1.0, 1.0, 1.0])
    td = make_batch(reward=[0.0] * 4, cost=[0.0] * 4, terminated=[False] * 4,
                    obs0=[-1.0, 0.0, 1.0, 2.0])
    out = loss(td)
    # w = .5 + 1·(3 − 2) = 1.5 for every sample; mean(w·UCB) = 1.5 · 3
    close(out["penalty_weight"], 1.5, 1e-6)
    close(out["loss_actor"], -2.0 + 4.5, 1e-5)
    per_sample = make_cal(penalty_weight="per_sample")
    set_critics(per_sample, "cost_qvalue_network_params", [[1.0], [2.0], [3.0]],
                obs_w=[1.0, 1.0, 1.0])
    # w = max(0, .5 + UCB − 2) = (0, 1, 2, 3): mean 1.5, mean(w·UCB) = (0 + 2.5 + 7 + 13.5)/4
    out = per_sample(td)
    close(out["penalty_weight"], 1.5, 1e-6)
    close(out["loss_actor"], -2.0 + 23 / 4, 1e-5)


def test_actor_gradient_flows_through_the_ucb_of_the_new_action():
    loss = make_cal(penalty_coef=1.0)  # w = 1
    # cost critics Q_j = b_j + a_j·Σ action with slopes (0, 1, 2): UCB slope = mean + k·std
    set_critics(loss, "cost_qvalue_network_params", [[1.0], [2.0], [3.0]], act_w=[0.0, 1.0, 2.0])
    set_critics(loss, "qvalue_network_params", [[4.0], [2.0]])
    td = make_batch(reward=[0.0], cost=[0.0], terminated=[False], action=[[0.0, 0.0]])
    torch.manual_seed(3)
    out = loss(td)
    a, _ = tanh_normal(replay_eps(3, 1)[1])
    s = a.sum().item()
    # Q_c(s, ã) = (1, 2 + s, 3 + 2s): mean 2 + s, sample std of (−1 − s, −s, 1 + s) = 1 + s
    ucb = 2 + s + 0.5 * abs(1 + s)
    # buffer action 0 → UCB(s, a) = 2.5, w = .5 + (2.5 − 2) = 1
    close(out["loss_actor"], -2.0 + 1.0 * ucb, 1e-5)


def test_soft_update_moves_both_target_ensembles_and_state_round_trips():
    loss = make_cal()
    updater = SoftUpdate(loss, tau=0.5)
    updater.init_()  # copies online → target; write the targets back afterwards
    set_critics(loss, "target_qvalue_network_params", [[3.0], [5.0]])
    set_critics(loss, "target_cost_qvalue_network_params", [[2.0], [0.0], [4.0]])
    updater.step()
    close(loss.target_cost_qvalue_network_params["module", "bias"], [[1.5], [1.0], [3.5]])
    close(loss.target_qvalue_network_params["module", "bias"], [[3.5], [3.5]])
    other = make_cal(lambda_init=2.0)
    other.load_state_dict(loss.state_dict())
    close(other.multiplier, 0.5, 1e-6)
    close(other.target_cost_qvalue_network_params["module", "bias"], [[1.5], [1.0], [3.5]])


def test_missing_cost_is_a_key_error():
    td = make_batch(**TERM_BATCH)
    del td["next", "cost"]
    with pytest.raises(KeyError, match="cost"):
        make_cal()(td)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"num_cost_qvalue_nets": 0}, "num_cost_qvalue_nets"),
        ({"ucb_k": -0.1}, "ucb_k"),
        ({"num_quantiles": 3}, "num_quantiles"),
        ({"num_qvalue_nets": 5}, "num_qvalue_nets"),
        ({"cvar_fraction": 0.5}, "cvar_fraction"),
        ({"penalty_coef": -1.0}, "penalty_coef"),
    ],
)
def test_constructor_errors_name_the_parameter(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make_cal(**kwargs)


# ---------------------------------------------------------------- config and builders


def test_algo_cal_config_has_the_authors_defaults_and_builds_the_loss():
    cfg = validate_config(compose_config("algo=cal"))
    algo, optim = cfg["algo"], cfg["optim"]
    assert (algo["cal"]["num_cost_qvalue_nets"], algo["cal"]["ucb_k"]) == (8, 0.5)
    assert (algo["penalty_coef"], algo["penalty_weight"], algo["lambda_init"]) == (
        10.0, "batch_mean", 0.6931)
    assert (optim["utd"], optim["batch_size"], optim["lr_lambda"]) == (10.0, 12, 3e-4)
    assert cfg["collector"]["warmup_frames"] == 5000
    cfg = validate_config(compose_config("algo=cal", "env=ToyHazard-v0", "algo.hidden=[8]"))
    env = make_env("ToyHazard-v0", seed=0)
    _, loss, _ = builders.make_loss(cfg, env, torch.device("cpu"))
    assert isinstance(loss, CALLoss)
    assert (loss.num_qvalue_nets, loss.num_cost_qvalue_nets, loss.ucb_k) == (2, 8, 0.5)
    assert loss.penalty_weight == "batch_mean"
    close(loss.multiplier, 0.6931, 1e-6)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["algo=coxq", "+algo.cal.ucb_k=1"], r"'algo.cal' is read only by algo.loss=cal"),
        (["algo=cal", "algo.num_quantiles=5"], r"algo.num_quantiles=5 is fixed to 1"),
        (["algo=cal", "algo.cost_target_action=mean"], r"cost_target_action='mean' is fixed"),
        (["algo=cal", "algo.exploration.mode=cox"], r"use algo.exploration.mode=none"),
        (["algo=cal", "algo.cal.num_cost_qvalue_nets=0"], r"'algo.cal.num_cost_qvalue_nets'"),
    ],
)
def test_bad_cal_config_is_rejected(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config(*overrides))


def test_script_smoke_on_mujoco(tmp_path):
    script = Path(__file__).resolve().parents[1] / "train_coxq.py"
    proc = subprocess.run(
        [sys.executable, str(script), "algo=cal", "env=SafetyHopperVelocity-v1", "frames=48",
         "collector.warmup_frames=16", "collector.num_envs=2", "collector.frames_per_batch=2",
         "eval.every_frames=48", "eval.episodes=1", "algo.hidden=[16,16]",
         "algo.cal.num_cost_qvalue_nets=2", "optim.utd=2", "optim.batch_size=8",
         "logger.backend=", "progress_bar=false", f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env=dict(os.environ, HYDRA_FULL_ERROR="1"),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 48 frames" in proc.stdout + proc.stderr
