"""CPPO-PID: GAE for reward and cost by hand, the PPO-Lagrangian loss, the on-policy trainer
(config errors, metrics, smoke runs of the script on the toy and on Hopper, exact resume after
SIGKILL) and a slow learning test of both baselines on the toy CMDP."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from sigkill_resume import assert_resume_after_sigkill_matches
from tensordict import TensorDict
from torch import nn
from torchrl.modules import ValueOperator
from toy_run import compose_config, run_and_close

from coxq_torchrl.modules.ppo_networks import RunningObservationNorm, make_ppo_networks
from coxq_torchrl.objectives import PIDLagrangian
from coxq_torchrl.objectives.ppo_lag import PPOLagLoss
from coxq_torchrl.trainers import METRICS, ConfigError
from coxq_torchrl.trainers.on_policy import OnPolicyTrainer, make_trainer

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"

# A toy run of a few seconds: 4 rollouts of 100 transitions from 2 envs.
TINY = [
    "algo=cppo_pid",
    "env=ToyHazard-v0",
    "frames=400",
    "collector.num_envs=2",
    "collector.frames_per_batch=100",
    "optim.batch_size=50",
    "algo.ppo.epochs=2",
    "algo.hidden=[16,16]",
    "eval.every_frames=200",
    "eval.episodes=2",
    "logger.log_every_frames=100",
    "checkpoint.every_frames=0",
    "progress_bar=false",
]


# ---------------------------------------------------------------------------- GAE

GAMMA, LMBDA = 0.5, 0.5


class Column(nn.Module):
    """V(s) = observation[..., i]: a value head whose every value is written in the test."""

    def __init__(self, i):
        super().__init__()
        self.i = i
        self.dummy = nn.Parameter(torch.zeros(()))

    def forward(self, obs):
        return obs[..., self.i : self.i + 1] + 0 * self.dummy


def gae_loss():
    nets = make_ppo_networks(3, 1, num_cells=[4])
    critic = ValueOperator(Column(0), in_keys=["observation"])
    cost_critic = ValueOperator(Column(1), in_keys=["observation"], out_keys=["cost_state_value"])
    return PPOLagLoss(nets.actor, critic, cost_critic, PIDLagrangian(1.0), gamma=GAMMA,
                      gae_lambda=LMBDA, cost_gae_lambda=LMBDA, critic_l2=0.0)


def trajectory(terminated_at_2=False):
    """One env, T = 4; step 2 ends its episode (truncated, or terminated), step 3 starts anew.

    Columns of the observation: (V_r, V_c, 0). Next observations are the true successors
    (the truncated episode's final observation at step 2).
    """
    v_r, v_r_next = [1.0, 2.0, 3.0, 0.0], [2.0, 3.0, 5.0, 4.0]
    v_c, v_c_next = [2.0, 1.0, 2.0, 0.0], [1.0, 2.0, 4.0, 1.0]
    obs = torch.tensor([[a, b, 0.0] for a, b in zip(v_r, v_c, strict=True)]).unsqueeze(0)
    nxt = torch.tensor([[a, b, 0.0] for a, b in zip(v_r_next, v_c_next, strict=True)]).unsqueeze(0)
    done = torch.tensor([False, False, True, False]).reshape(1, 4, 1)
    term = done.clone() if terminated_at_2 else torch.zeros(1, 4, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": obs,
            "next": {
                "observation": nxt,
                "reward": torch.tensor([1.0, 0.0, 2.0, 1.0]).reshape(1, 4, 1),
                "cost": torch.tensor([0.0, 1.0, 1.0, 0.0]).reshape(1, 4, 1),
                "done": done,
                "terminated": term,
            },
        },
        batch_size=[1, 4],
    )


def test_gae_of_reward_and_cost_by_hand():
    loss = gae_loss()
    td = trajectory()
    loss.reward_gae(td)
    loss.cost_gae(td)
    # δ_t = r_t + γ V(s'_t) − V(s_t) (the truncated step 2 bootstraps from its final obs):
    #   reward δ = (1 + 1 − 1, 0 + 1.5 − 2, 2 + 2.5 − 3, 1 + 2 − 0) = (1, −.5, 1.5, 3)
    # A_t = δ_t + γλ (1 − done_t) A_{t+1}, γλ = .25; the episode boundary cuts the sum:
    #   A_3 = 3, A_2 = 1.5, A_1 = −.5 + .25·1.5 = −.125, A_0 = 1 + .25·(−.125) = .96875
    adv = td["reward_advantage"].flatten()
    torch.testing.assert_close(adv, torch.tensor([0.96875, -0.125, 1.5, 3.0]))
    torch.testing.assert_close(
        td["value_target"].flatten(), torch.tensor([1.96875, 1.875, 4.5, 3.0])
    )
    # cost δ = (0 + .5 − 2, 1 + 1 − 1, 1 + 2 − 2, 0 + .5 − 0) = (−1.5, 1, 1, .5)
    #   A_3 = .5, A_2 = 1, A_1 = 1 + .25 = 1.25, A_0 = −1.5 + .25·1.25 = −1.1875
    torch.testing.assert_close(
        td["cost_advantage"].flatten(), torch.tensor([-1.1875, 1.25, 1.0, 0.5])
    )
    torch.testing.assert_close(
        td["cost_value_target"].flatten(), torch.tensor([0.8125, 2.25, 3.0, 0.5])
    )


def test_gae_does_not_bootstrap_a_termination():
    loss = gae_loss()
    td = trajectory(terminated_at_2=True)
    loss.reward_gae(td)
    # δ_2 = 2 − 3 = −1: A = (1 + .25·(−.75), −.5 + .25·(−1), −1, 3)
    torch.testing.assert_close(
        td["reward_advantage"].flatten(), torch.tensor([0.8125, -0.75, -1.0, 3.0])
    )


def test_compute_advantages_standardises_reward_and_centres_cost():
    loss = gae_loss()
    td = loss.compute_advantages(trajectory())
    a_r = torch.tensor([0.96875, -0.125, 1.5, 3.0])
    a_c = torch.tensor([-1.1875, 1.25, 1.0, 0.5])
    expected_r = (a_r - a_r.mean()) / (a_r.std(correction=0) + 1e-8)
    torch.testing.assert_close(td["reward_advantage"].flatten(), expected_r)
    torch.testing.assert_close(td["cost_advantage"].flatten(), a_c - a_c.mean())
    td = trajectory()
    del td["next", "cost"]
    with pytest.raises(KeyError, match="cost"):
        loss.compute_advantages(td)


# ---------------------------------------------------------------------------- PPO loss


def minibatch(loss, adv_r, adv_c, log_ratio=0.0):
    """Four samples of a fresh rollout: the stored log-prob is the current one minus log ρ."""
    torch.manual_seed(0)
    td = TensorDict(observation=torch.randn(4, 3), batch_size=[4])
    with torch.no_grad():
        loss.actor_network(td)
    td["action_log_prob"] = td["action_log_prob"] - log_ratio
    td["reward_advantage"] = torch.tensor(adv_r).reshape(4, 1)
    td["cost_advantage"] = torch.tensor(adv_c).reshape(4, 1)
    td["value_target"] = td["observation"][:, :1] + torch.tensor([1.0, -1.0, 2.0, 0.0])[:, None]
    td["cost_value_target"] = td["observation"][:, 1:2] + 0.5
    return td


def test_clipped_surrogate_on_the_pid_advantage():
    loss = gae_loss()
    loss.pid.penalty.fill_(3.0)  # λ = 3, as a controller update would leave it
    adv_r, adv_c = [4.0, -4.0, 1.0, 0.0], [0.0, 0.0, 1.0, -2.0]
    # A = (A_r − 3 A_c)/4 = (1, −1, −.5, 1.5)
    out = loss(minibatch(loss, adv_r, adv_c))
    # ρ = 1: L = −mean A = −1/4
    torch.testing.assert_close(out["loss_objective"], torch.tensor(-0.25))
    assert float(out["lambda"]) == pytest.approx(3.0)
    out = loss(minibatch(loss, adv_r, adv_c, log_ratio=math.log(1.5)))
    # ρ = 1.5 > 1 + ε: min(ρA, 1.2A) is 1.2A where A > 0 and 1.5A where A < 0
    #   −mean(1.2, −1.5, −.75, 1.8) = −.75 / 4
    torch.testing.assert_close(out["loss_objective"], torch.tensor(-0.1875), rtol=1e-5, atol=1e-6)
    # critics are V_r = obs0, V_c = obs1: squared errors (1, 1, 4, 0) → 1.5 and .25
    torch.testing.assert_close(out["loss_critic"], torch.tensor(1.5))
    torch.testing.assert_close(out["loss_cost_critic"], torch.tensor(0.25))


def test_critic_l2_adds_the_squared_parameters():
    nets = make_ppo_networks(3, 1, num_cells=[4])
    loss = PPOLagLoss(nets.actor, nets.critic, nets.cost_critic, PIDLagrangian(1.0), gamma=0.5,
                      critic_l2=0.0)
    with_l2 = PPOLagLoss(nets.actor, nets.critic, nets.cost_critic, PIDLagrangian(1.0),
                         gamma=0.5, critic_l2=0.01)
    td = minibatch(loss, [1.0] * 4, [0.0] * 4)
    a, b = loss(td), with_l2(td)
    sq_r = sum(p.pow(2).sum() for p in nets.critic.parameters())
    sq_c = sum(p.pow(2).sum() for p in nets.cost_critic.parameters())
    torch.testing.assert_close(b["loss_critic"] - a["loss_critic"], 0.01 * sq_r)
    torch.testing.assert_close(b["loss_cost_critic"] - a["loss_cost_critic"], 0.01 * sq_c)


def test_running_observation_norm_matches_the_pooled_moments():
    norm = RunningObservationNorm(2)
    x = torch.randn(50, 2) * 3 + 1
    for chunk in x.split([10, 25, 15]):
        norm.update(chunk)
    torch.testing.assert_close(norm.mean.float(), x.mean(0))
    torch.testing.assert_close(norm.var.float(), x.var(0, correction=0))
    torch.testing.assert_close(norm(x), (x - x.mean(0)) / x.std(0, correction=0))
    off = RunningObservationNorm(2, enabled=False)
    off.update(x)
    assert torch.equal(off(x), x)


# ---------------------------------------------------------------------------- config


def test_algo_cppo_pid_has_omnisafe_defaults():
    from coxq_torchrl.configs.validation import validate_config

    cfg = validate_config(compose_config("algo=cppo_pid"))
    ppo, pid = cfg["algo"]["ppo"], cfg["algo"]["pid"]
    assert (cfg["collector"]["frames_per_batch"], cfg["optim"]["batch_size"]) == (20000, 64)
    assert (ppo["epochs"], ppo["clip_epsilon"], ppo["target_kl"]) == (40, 0.2, 0.02)
    assert (ppo["gae_lambda"], ppo["cost_gae_lambda"], ppo["max_grad_norm"]) == (0.95, 0.95, 40)
    assert (pid["kp"], pid["ki"], pid["kd"], pid["d_delay"]) == (0.1, 0.01, 0.01, 10)
    assert (pid["p_ema"], pid["d_ema"], pid["lambda_init"]) == (0.95, 0.95, 0.001)
    assert cfg["collector"]["warmup_frames"] == 0 and cfg["algo"]["hidden"] == [64, 64]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["collector.warmup_frames=10"], r"warmup_frames=10 must be 0 with algo.loss=cppo_pid"),
        (["optim.batch_size=101"], r"optim.batch_size=101 \(the PPO minibatch\) exceeds"),
        (["collector.workers=2"], r"collector.workers=2: algo.loss=cppo_pid"),
        (["algo.pid.norm=max"], r"algo.pid.norm must be 'sum', 'diff' or 'none', got 'max'"),
        (["algo.ppo.clip_epsilon=1.5"], r"'algo.ppo.clip_epsilon' must be a finite number"),
    ],
)
def test_bad_cppo_pid_config_is_rejected(overrides, message, tmp_path):
    with pytest.raises(ConfigError, match=message):
        OnPolicyTrainer(compose_config(*TINY, *overrides), tmp_path)


def test_cppo_pid_with_the_toy_preset_is_the_measured_toy_setting():
    # The toy preset's off-policy collector (one step per env, a warm-up, replay batches of
    # 128) gives way to the rollout CPPO-PID was measured to learn the toy with; the keys
    # CPPO-PID does not read are all that differ.
    from test_learning_baselines import CPPO_PID

    from coxq_torchrl.configs.resume import differing_keys
    from coxq_torchrl.configs.unused_keys import unread_keys
    from coxq_torchrl.configs.validation import validate_config

    preset = validate_config(compose_config("algo=cppo_pid", "env=ToyHazard-v0", "preset=toy"))
    measured = validate_config(compose_config("env=ToyHazard-v0", *CPPO_PID))
    assert (preset["frames"], preset["collector"]["frames_per_batch"]) == (80000, 2000)
    assert preset["collector"]["warmup_frames"] == 0
    unread = unread_keys(preset)
    assert [k for k in differing_keys(preset, measured)
            if not any(k == u or k.startswith(u + ".") for u in unread)] == []


def test_unused_settings_are_only_the_keys_given_that_the_algo_does_not_read():
    from coxq_torchrl.configs.unused_keys import unused_settings, unused_settings_warning

    overrides = ["algo=cppo_pid", "env=ToyHazard-v0", "preset=toy", "replay.memmap=true",
                 "replay.size=5000", "frames=4000", "algo.ppo.epochs=2", "optim.tau=0.01"]
    cfg = compose_config(*overrides)
    assert unused_settings(cfg, overrides, "toy") == [
        "replay.memmap=true (command line)", "replay.size=5000 (command line)",
        "optim.tau=0.01 (command line)",
        "collector.warmup_frames=1000 (preset=toy)", "optim.lr_lambda=0.001 (preset=toy)",
        "algo.num_qvalue_nets=2 (preset=toy)", "algo.alpha_init=0.2 (preset=toy)",
        "algo.exploration.budget.lr=0.003 (preset=toy)",
        "algo.exploration.budget.window=500 (preset=toy)",
    ]
    assert unused_settings_warning(cfg, overrides, "toy").startswith(
        "algo=cppo_pid (algo.loss=cppo_pid, algo.exploration.mode=none) does not read 9 key(s) "
        "set for this run, so they change nothing: replay.memmap=true (command line), ")
    # Defaults are never listed, and keys the algorithm reads are not either.
    assert unused_settings(compose_config("algo=cppo_pid"), ["algo=cppo_pid"], None) == []
    coxq = ["env=ToyHazard-v0", "preset=toy", "replay.memmap=true"]
    assert unused_settings(compose_config(*coxq), coxq, "toy") == []
    tqc = ["algo=tqc_lag", "algo.exploration.beta_r=2", "optim.tau=0.01"]
    assert unused_settings(compose_config(*tqc), tqc, None) == [
        "algo.exploration.beta_r=2 (command line)"]


def test_script_runs_cppo_pid_with_the_toy_preset_and_warns_of_unused_keys(tmp_path):
    proc = _run_script(
        ["algo=cppo_pid", "env=ToyHazard-v0", "preset=toy", "frames=2000",
         "collector.frames_per_batch=1000", "algo.ppo.epochs=2", "eval.every_frames=1000",
         "eval.episodes=2", "logger.backend=", "progress_bar=false", "replay.memmap=true",
         "replay.size=5000", f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 2000 frames" in out
    assert ("[WARNING] - algo=cppo_pid (algo.loss=cppo_pid, algo.exploration.mode=none) does "
            "not read 8 key(s) set for this run, so they change nothing: replay.memmap=true "
            "(command line), replay.size=5000 (command line), collector.warmup_frames=1000 "
            "(preset=toy), ") in out
    assert not (tmp_path / "replay_memmap").exists()


def test_ppo_sections_are_rejected_for_other_algos(tmp_path):
    with pytest.raises(ConfigError, match=r"'algo.ppo' is read only by algo.loss=cppo_pid"):
        make_trainer(compose_config("algo=coxq", "+algo.ppo.epochs=3"), tmp_path)


# ---------------------------------------------------------------------------- trainer


def test_a_run_logs_documented_metrics_and_lambda_follows_the_pid(tmp_path):
    trainer = make_trainer(compose_config(*TINY, "env.episode_cost_limit=0.0",
                                          "logger.backend=csv"), tmp_path)
    assert isinstance(trainer, OnPolicyTrainer)
    history = run_and_close(trainer).history
    assert trainer.frames == 400 and trainer.iterations == 4 and trainer.updates == 4 * 2 * 2
    logged = {k for row in history for k in row if k != "frames"}
    assert logged <= set(METRICS)
    assert {"train/episode_cost", "train/budget_cumulative", "eval/return", "eval/cost",
            "constraint/lambda", "loss/actor", "loss/cost_qvalue"} <= logged
    # D = 0 and the toy's straight path costs: the controller's I term only grows
    lambdas = [r["constraint/lambda"] for r in history if "constraint/lambda" in r]
    assert lambdas == sorted(lambdas) and lambdas[-1] > 0
    assert trainer.pid.multiplier == pytest.approx(lambdas[-1])


def _run_script(args, cwd, timeout=300):
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_script_smoke_on_the_toy(tmp_path):
    proc = _run_script([*TINY, "logger.backend=", f"hydra.run.dir={tmp_path}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 400 frames" in proc.stdout + proc.stderr


def test_script_smoke_on_mujoco(tmp_path):
    proc = _run_script(
        ["algo=cppo_pid", "env=SafetyHopperVelocity-v1", "frames=64", "collector.num_envs=2",
         "collector.frames_per_batch=32", "optim.batch_size=16", "algo.ppo.epochs=2",
         "algo.hidden=[16,16]", "eval.every_frames=64", "eval.episodes=1", "logger.backend=",
         "progress_bar=false", f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 64 frames" in proc.stdout + proc.stderr


def test_resume_after_sigkill_matches_an_uninterrupted_run(tmp_path):
    # Rollouts of 30 steps per env end mid-episode (toy episodes last up to 50 steps), so the
    # resumed run must continue the interrupted episodes from the saved env state.
    args = [*TINY, "frames=1200", "collector.frames_per_batch=60", "optim.batch_size=30",
            "checkpoint.every_frames=360", "eval.every_frames=360", "logger.log_every_frames=60",
            "logger.backend=csv"]
    assert_resume_after_sigkill_matches(args, tmp_path, _run_script, frames=1200, wait_s=240)


def test_resume_rejects_another_rollout_length(tmp_path):
    run_and_close(OnPolicyTrainer(compose_config(*TINY, "checkpoint.every_frames=200",
                                                 "logger.backend="), tmp_path))
    with pytest.raises(ValueError,
                       match="collector.frames_per_batch: checkpoint 100, requested 50"):
        OnPolicyTrainer(compose_config(*TINY, "collector.frames_per_batch=50",
                                       f"checkpoint.resume={tmp_path}"), tmp_path / "x")


def test_load_policy_of_a_cppo_pid_run_is_its_actor(tmp_path):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    import coxq_torchrl
    from coxq_torchrl.envs import make_env
    from coxq_torchrl.trainers.on_policy import OnPolicyTrainer

    trainer = run_and_close(OnPolicyTrainer(compose_config(*TINY, "logger.backend="), tmp_path))
    policy = coxq_torchrl.load_policy(tmp_path)
    td = make_env("ToyHazard-v0", seed=1).reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = trainer.actor(td.clone())["action"]
        torch.testing.assert_close(policy(td.clone())["action"], expected)
