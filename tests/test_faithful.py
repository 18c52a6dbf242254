"""The authors' settings as the trainer runs them: δ frozen through the warm-up, the per-family
presets, observation normalisation (docs/ALGORITHM.md, "Presets")."""

import math

import pytest
from toy_run import TOY_RUN, compose_config

from coxq_torchrl.configs.validation import validate_config
from coxq_torchrl.trainers import ConfigError, Trainer

TINY = [*TOY_RUN, "frames=120", "eval.every_frames=0", "logger.log_every_frames=10",
        "checkpoint.every_frames=0"]


# ------------------------------------------------------------------------- δ in the warm-up
def test_delta_stays_at_init_through_the_warmup_and_moves_after(tmp_path):
    # Budget lr large enough that one step is visible; the toy task's d keeps c̄ - d away from 0.
    trainer = Trainer(compose_config(*TINY, "algo.exploration.budget.lr=1e-2"), tmp_path)
    try:
        budget = trainer._budget
        assert budget.frozen and budget.unfreeze_after == 40
        history = trainer.run()
    finally:
        trainer.close()
    deltas = {row["frames"]: row["cox/delta"] for row in history if "cox/delta" in row}
    init = trainer.cfg["algo"]["exploration"]["budget"]["delta_init"]
    assert init == pytest.approx(math.e)
    assert [deltas[f] for f in (10, 20, 30, 40)] == [pytest.approx(init, abs=1e-12)] * 4
    assert all(abs(deltas[f] - init) > 1e-3 for f in (50, 60, 120))  # learning: δ adapts
    assert budget._adam_t.item() == 120 - 40  # one step per transition after the warm-up


# ------------------------------------------------------------------ policy delay, λ warm-up
def _adam_steps(opt):
    return [int(s["step"]) for s in opt.state.values()][0]


def test_policy_delay_and_lambda_frozen_updates(tmp_path):
    cfg = compose_config(*TINY, "optim.policy_delay=2", "optim.lambda_frozen_updates=30")
    trainer = Trainer(cfg, tmp_path)
    try:
        trainer.run()
        # 2 updates per batch of 2 frames from the batch that reaches the warm-up (frame 40)
        assert trainer.updates == 120 - 40 + 2
        assert _adam_steps(trainer.optimizers["critic"]) == 82  # every update
        assert _adam_steps(trainer.optimizers["actor"]) == 41  # updates 2, 4, ..., 82
        assert _adam_steps(trainer.optimizers["alpha"]) == 41
        # λ: the policy updates after the first 30 updates, i.e. updates 32, 34, ..., 82
        assert _adam_steps(trainer.optimizers["lambda"]) == 26
    finally:
        trainer.close()


# ------------------------------------------------------------------------ presets, composed
# Every value the authors' code runs with, per family (docs/ALGORITHM.md, "Presets"); the keys
# are dotted config paths.
AUTHORS = {
    ("env=SafetyPointGoal1-v0", "preset=navigation"): {
        "frames": 1_200_000,
        "env.episode_cost_limit": 10.0,
        "env.gamma": 0.975,
        "env.normalize_observations": False,
        "algo.q_cost_limit": 1.0,
        "algo.num_qvalue_nets": 5,
        "algo.num_quantiles": 32,
        "algo.top_quantiles_to_drop_per_net": 0,
        "algo.bottom_cost_quantiles_to_drop_per_net": 0,
        "algo.cvar_fraction": 0.5,
        "algo.cost_target_action": "mean",
        "algo.penalty_coef": 10.0,
        "algo.penalty_weight": "batch_mean",
        "algo.multiplier": "linear",
        "algo.lambda_init": 0.01,
        "algo.lambda_max": 100.0,
        "algo.alpha_init": 1e-5,
        "algo.fixed_alpha": True,
        "algo.exploration.mode": "cox",
        "algo.exploration.beta_r": 3.0,
        "algo.exploration.beta_c": 3.0,
        "algo.exploration.bounds_std": "sample",
        "algo.exploration.reward_ub_spread": "per_slot",
        "algo.exploration.cap_bound": "mean",
        "algo.exploration.cap_limit": 1.0,
        "algo.exploration.rectify": "alm",
        "algo.exploration.rectify_coef": 1.0,
        "algo.exploration.budget.enabled": True,
        "algo.exploration.budget.parametrization": "linear",
        "algo.exploration.budget.delta_init": 4.0,
        "algo.exploration.budget.lr": 5e-4,
        "algo.exploration.budget.delta_min": 0.05,
        "algo.exploration.budget.delta_max": 6.0,
        "algo.exploration.budget.target": 2.5,
        "algo.exploration.budget.window": 1280,
        "algo.exploration.budget.step_every": 2,
        "optim.lr_lambda": 5e-4,
        "optim.policy_delay": 2,
        "optim.lr_actor": 3e-4,
        "optim.lr_critic": 3e-4,
        "optim.batch_size": 256,
        "optim.tau": 0.005,
        "collector.warmup_frames": 10_000,
    },
    ("env=SmartsTJunction-v0", "preset=driving"): {
        "algo.q_cost_limit": 2.5,
        "algo.top_quantiles_to_drop_per_net": 0,
        "algo.bottom_cost_quantiles_to_drop_per_net": 0,
        "algo.cost_target_clamp": [0.0, 10.0],
        "algo.cvar_fraction": 0.52,
        "algo.penalty_coef": 10.0,
        "algo.penalty_weight": "batch_mean",
        "algo.multiplier": "log",
        "algo.lambda_init": 2.718281828,
        "algo.log_lambda_min": -7.0,
        "algo.exploration.beta_r": 3.0,
        "algo.exploration.beta_c": 3.0,
        "algo.exploration.bounds_std": "sample",
        "algo.exploration.reward_ub_spread": "per_slot",
        "algo.exploration.reward_ub_fraction": 0.48,
        "algo.exploration.cost_lb_tail": "lower",
        "algo.exploration.cost_lb_fraction": 0.48,
        "algo.exploration.rectify": "alm",
        "algo.exploration.rectify_coef": 10.0,
        "algo.exploration.delta": 3.0,
        "algo.exploration.mgda": "always",
        "algo.exploration.rising_step": "zero",
        "algo.exploration.budget.enabled": False,
        "optim.lr_lambda": 1e-4,
        "optim.policy_delay": 2,
        "optim.lambda_frozen_updates": 51_200,
    },
    ("algo=orac_authors",): {
        "algo.name": "orac_authors",
        "algo.exploration.mode": "optimistic",
        "algo.exploration.delta": 4.0,
        "algo.exploration.cost_lb_tail": "lower",
        "algo.exploration.cost_lb_fraction": 0.52,
        "algo.exploration.budget.enabled": False,
        "algo.cvar_fraction": 0.52,  # the actor keeps the CVaR tail
        "env.normalize_observations": True,
    },
    (): {  # the velocity setting (coxq_torchrl/configs/algo/coxq.yaml)
        "env.normalize_observations": True,
        "algo.exploration.rectify": "cap",
        "algo.exploration.cap_bound": "cvar",
        "algo.exploration.bounds_std": "population",
        "algo.exploration.reward_ub_spread": "critic_means",
        "algo.exploration.budget.window": 2560,
        "algo.exploration.budget.lr": 1e-4,
        "algo.exploration.budget.parametrization": "log",
        "optim.policy_delay": 1,
    },
}


def _get(cfg, dotted):
    for part in dotted.split("."):
        cfg = cfg[part]
    return cfg


@pytest.mark.parametrize("overrides", list(AUTHORS), ids=lambda o: " ".join(o) or "velocity")
def test_composed_presets_have_the_authors_values(overrides):
    cfg = validate_config(compose_config(*overrides))
    got = {key: _get(cfg, key) for key in AUTHORS[overrides]}
    assert got == AUTHORS[overrides]


def test_navigation_preset_reaches_the_parts(tmp_path):
    cfg = compose_config("env=SafetyPointGoal1-v0", "preset=navigation", "frames=20",
                         "collector.warmup_frames=10", "optim.batch_size=8",
                         "logger.backend=", "eval.every_frames=0", "checkpoint.every_frames=0",
                         "algo.hidden=[8]", "progress_bar=false")
    trainer = Trainer(cfg, tmp_path)
    try:
        assert trainer.q_cost_limit == 1.0 and trainer.loss.q_cost_limit.item() == 1.0
        policy, budget = trainer.policy, trainer._budget
        assert (policy.cap_bound, policy.cap_limit, policy.rectify) == ("mean", 1.0, "alm")
        assert policy.penalty_coef == 1.0 and policy.bounds_std == "sample"
        assert policy.reward_ub_spread == "per_slot"
        assert (budget.parametrization, budget.delta, budget.target) == ("linear", 4.0, 2.5)
        assert (budget.delta_min, budget.step_every, budget.window) == (0.05, 2, 1280)
        assert trainer.loss.penalty_weight == "batch_mean"
    finally:
        trainer.close()


def test_driving_preset_reaches_the_parts_on_any_env(tmp_path):
    cfg = compose_config(*TINY, "preset=driving")
    trainer = Trainer(cfg, tmp_path)
    try:
        loss, policy = trainer.loss, trainer.policy
        assert loss.q_cost_limit.item() == 2.5 and loss.cost_target_clamp == (0.0, 10.0)
        assert loss.lagrange.log_lambda_min == -7.0
        assert (policy.cost_lb_tail, policy.cost_lb_fraction, policy.reward_ub_fraction) == (
            "lower", 0.48, 0.48)
        assert trainer._budget is None and policy.delta == 3.0
    finally:
        trainer.close()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("algo.exploration.budget.parametrization=linear",
         r"budget.delta_min must be in \(0, delta_max=6.0\) with 'linear', got 0.0"),
        ("algo.exploration.budget.delta_min=3.0",
         r"budget.delta_init must be in \[delta_min=3.0, delta_max=6.0\] and > 0, got 2.71"),
        ("algo.exploration.bounds_std=sample", r"needs algo.num_qvalue_nets >= 2"),
        ("algo.cost_target_clamp=[1.0,0.0]", r"'algo.cost_target_clamp' must be null or a pair"),
        ("algo.q_cost_limit=-1", r"'algo.q_cost_limit' must be null or a finite number"),
        ("algo.exploration.cap_bound=max", r"'algo.exploration.cap_bound' must be one of"),
        ("algo.exploration.rectify=soft", r"'algo.exploration.rectify' must be one of"),
        ("optim.policy_delay=0", r"'optim.policy_delay' must be an integer >= 1"),
        ("algo.log_lambda_min=1.0", r"algo.lambda_init=1.0 is below exp\(log_lambda_min=1.0\)"),
    ],
)
def test_new_keys_are_validated(override, message):
    extra = ["algo.num_qvalue_nets=1"] if "bounds_std" in override else []
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config(override, *extra))


# ------------------------------------------------------------------ observation normalisation
NORM = [*TINY, "env.normalize_observations=true", "replay.size=200"]


def test_train_env_statistics_are_the_hand_computed_running_moments():
    import torch

    from coxq_torchrl.trainers import builders
    from coxq_torchrl.transforms.observation_norm import find_observation_norm

    cfg = validate_config(compose_config(*NORM))
    env = builders.make_train_env(cfg)
    norm = find_observation_norm(env)
    td = env.rollout(7, break_when_any_done=False)  # 2 copies: 2 resets + 7 steps each
    raw = torch.cat([td["observation_raw"][:, 0], td["next", "observation_raw"].reshape(-1, 6)])
    raw = raw.double()
    assert int(norm._count["observation"]) == raw.shape[0] == 16
    mean = raw.sum(0) / 16
    std = ((raw - mean) ** 2).sum(0).div(16).sqrt()
    torch.testing.assert_close(norm.loc["observation"].double(), mean, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(norm.scale["observation"].double(), std.clamp_min(1e-6),
                               rtol=1e-4, atol=1e-5)
    # what the policy sees is the raw observation under the statistics of that step
    last = td["next"][:, -1]
    torch.testing.assert_close(
        last["observation"], (last["observation_raw"] - norm.loc["observation"])
        / norm.scale["observation"], rtol=1e-5, atol=1e-5)
    env.close()


def test_one_normalisation_for_collection_replay_evaluation(tmp_path):
    import torch

    from coxq_torchrl.transforms.observation_norm import find_observation_norm

    trainer = Trainer(compose_config(*NORM, "eval.every_frames=60", "eval.episodes=2"), tmp_path)
    try:
        trainer.run()
        norm = find_observation_norm(trainer.train_env)
        loc, scale = norm.loc["observation"], norm.scale["observation"]
        # The buffer keeps raw observations and renormalises each sample with today's stats.
        stored = trainer.replay.storage.get(torch.arange(len(trainer.replay)))
        assert "observation" not in stored.keys() and "observation_raw" in stored.keys()
        sample = trainer.replay.sample()
        for prefix in ((), ("next",)):
            torch.testing.assert_close(
                sample[(*prefix, "observation")],
                (sample[(*prefix, "observation_raw")] - loc) / scale)
        # The evaluation env: frozen, with the training statistics.
        trainer.evaluate()
        eval_norm = find_observation_norm(trainer.eval_env)
        assert eval_norm.frozen
        torch.testing.assert_close(eval_norm.loc["observation"], loc)
        torch.testing.assert_close(eval_norm.scale["observation"], scale)
        count = int(norm._count["observation"])
        trainer.evaluate()
        assert int(norm._count["observation"]) == count  # evaluation never updates them
    finally:
        trainer.close()


def _stats(trainer):
    from coxq_torchrl.transforms.observation_norm import find_observation_norm

    norm = find_observation_norm(trainer.train_env)
    return norm._loc.clone(), norm._var.clone(), norm._count.clone()


def test_resumed_run_continues_with_identical_statistics(tmp_path):
    full = Trainer(compose_config(*NORM), tmp_path / "full")
    try:
        full.run()
        expected = _stats(full)
        expected_losses = [r["loss/qvalue"] for r in full.history if "loss/qvalue" in r]
    finally:
        full.close()
    first = Trainer(compose_config(*NORM, "frames=60", "checkpoint.every_frames=60"),
                    tmp_path / "cut")
    try:
        first.run()
        at_cut = _stats(first)
    finally:
        first.close()
    resumed = Trainer(compose_config(*NORM, f"checkpoint.resume={tmp_path / 'cut'}"),
                      tmp_path / "unused")
    try:
        for got, want in zip(_stats(resumed), at_cut, strict=True):
            assert (got == want).all()  # restored exactly from the checkpoint
        resumed.run()
        for got, want in zip(_stats(resumed), expected, strict=True):
            assert (got == want).all()  # and it continues as the uninterrupted run
        losses = [r["loss/qvalue"] for r in resumed.history if "loss/qvalue" in r]
        assert len(losses) == 6 and losses == expected_losses[-len(losses):]
    finally:
        resumed.close()


def test_normalisation_with_collector_workers_is_a_config_error():
    with pytest.raises(ConfigError, match="env.normalize_observations=true with collector"):
        validate_config(compose_config(*NORM, "collector.workers=2"))
