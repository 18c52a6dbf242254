"""Configs that would train nothing are rejected before anything is built, and the task's
horizon and cost limit come from the task registry (an override reaches the env or fails)."""

import pytest
from toy_run import CONFIGS, compose_config, run_and_close

from coxq_torchrl.configs.run_plan import planned_updates
from coxq_torchrl.envs import available_envs, get_task
from coxq_torchrl.trainers import ConfigError, Trainer, builders, validate_config
from coxq_torchrl.trainers.on_policy import make_trainer


@pytest.mark.parametrize("overrides, message", [
    (["optim.batch_size=512", "replay.size=300"],
     r"optim.batch_size=512 > replay.size=300: the buffer never holds a batch"),
    (["env=ToyHazard-v0", "frames=2000", "collector.warmup_frames=1000", "optim.batch_size=4000"],
     r"optim.batch_size=4000 > frames=2000"),
    (["frames=5000"], r"collector.warmup_frames=10000 >= frames=5000: the whole run would be "
                      r"random warm-up"),
    (["frames=10000"], r"collector.warmup_frames=10000 >= frames=10000"),
    (["env=ToyHazard-v0", "env.horizon=10"],
     r"env.horizon=10 but ToyHazard-v0 truncates its episodes at 50 steps \(its entry in the "
     r"task registry\)"),
    (["env=ToyHazard-v0", "env.horizon=50", "+env.kwargs.horizon=20"],
     r"env.horizon=50 but ToyHazard-v0 truncates its episodes at 20 steps \(env.kwargs.horizon\)"),
    (["env=ToyHazard-v0", "optim.cudagraphs=true"],
     r"optim.cudagraphs=true needs device=cuda: CUDA graphs capture GPU kernels; got "
     r"device='cpu'"),
    (["env=ToyHazard-v0", "algo=tqc_lag", "collector.compile_policy=true"],
     r"collector.compile_policy=true has no effect with algo.loss=tqc_cost and "
     r"algo.exploration.mode=none"),
])
def test_configs_that_train_nothing_are_rejected_before_building(overrides, message,
                                                                 monkeypatch, tmp_path):
    def fail(*args, **kwargs):
        raise AssertionError("an env was built before validation")

    monkeypatch.setattr(builders, "make_train_env", fail)
    with pytest.raises(ConfigError, match=message):
        Trainer(compose_config(*overrides), tmp_path)


def test_horizon_and_cost_limit_come_from_the_registry():
    for env in ["ToyHazard-v0", "SafetyHopperVelocity-v1", "SafetyPointGoal1-v0",
                "SafeCheetahRun-dmc"]:
        resolved = validate_config(compose_config(f"env={env}"))["env"]
        task = get_task(env)
        assert (resolved["horizon"], resolved["episode_cost_limit"]) == (
            task.horizon, task.episode_cost_limit)


def test_env_configs_do_not_repeat_the_registry():
    for path in (CONFIGS / "env").glob("*.yaml"):
        text = path.read_text()
        for key in ("horizon", "episode_cost_limit"):
            lines = [ln for ln in text.splitlines() if ln.startswith(f"{key}:")]
            assert all(ln.split("#")[0].split(":")[1].strip() == "null" for ln in lines), path


def test_a_horizon_kwarg_reaches_the_env_and_the_config():
    full = validate_config(compose_config("env=ToyHazard-v0", "+env.kwargs.horizon=20"))
    resolved = full["env"]
    assert resolved["horizon"] == 20
    assert builders.q_cost_limit(full) == pytest.approx((2.0 / 20) / (1 - 0.95))


def test_a_cost_limit_override_reaches_the_learner():
    resolved = validate_config(compose_config("env=ToyHazard-v0", "env.episode_cost_limit=4.0"))
    assert resolved["env"]["episode_cost_limit"] == 4.0
    assert builders.q_cost_limit(resolved) == pytest.approx((4.0 / 50) / 0.05)


def test_every_env_config_validates():
    names = {p.stem for p in (CONFIGS / "env").glob("[!_]*.yaml")}
    assert names <= set(available_envs())
    for name in sorted(names):
        validate_config(compose_config(f"env={name}"))


@pytest.mark.parametrize("overrides, message", [
    (["algo.multiplier=log", "algo.lambda_init=0"],
     r"algo.lambda_init must be > 0 with multiplier='log' \(λ = exp\(m\)\), got 0"),
    (["algo.multiplier=linear", "algo.lambda_init=5", "algo.lambda_max=2"],
     r"algo.lambda_init must be in \[0, lambda_max=2.0\] with multiplier='linear', got 5"),
    (["algo.lambda_init=0.01", "algo.log_lambda_min=-1"],
     r"algo.lambda_init=0.01 is below exp\(log_lambda_min=-1.0\)"),
    (["algo=cal", "algo.lambda_init=0", "algo.multiplier=log"],
     r"algo.lambda_init must be > 0 with multiplier='log'"),
])
def test_multiplier_options_are_checked_by_the_multiplier_itself(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config("env=ToyHazard-v0", "preset=toy", *overrides))


@pytest.mark.parametrize("overrides, message", [
    # 3004 frames from the batch ending at the warm-up's end (1000) to 4000: 0.3 updates
    (["env=ToyHazard-v0", "preset=toy", "optim.utd=0.0001"],
     r"optim.utd=0.0001 would make 0 gradient updates: optim.utd x the 3004 frames collected "
     r"once updates start .* = 0.3004 < 1, .* use optim.utd >= 0.0003329 \(1/3004\)"),
    (["env=ToyHazard-v0", "preset=toy", "collector.frames_per_batch=3000", "frames=2000"],
     r"collector.frames_per_batch=3000 > frames=2000: the whole run would be a single batch, "
     r"collected before the first update"),
    (["algo=cppo_pid", "env=ToyHazard-v0", "frames=2000"],
     r"collector.frames_per_batch=20000 > frames=2000: algo.loss=cppo_pid collects whole "
     r"rollouts .* would train 20000 frames, not 2000; .* collector.frames_per_batch=2000"),
    (["algo=cppo_pid", "env=ToyHazard-v0", "frames=30000"],
     r"frames=30000 is not a multiple of collector.frames_per_batch=20000: .* would train "
     r"40000 frames, not 30000; use frames=20000 or frames=40000"),
    (["env=ToyHazard-v0", "preset=toy", "frames=1234"],
     r"frames=1234 is not a multiple of collector.frames_per_batch=4: .* would train 1236 "
     r"frames"),
    # random actions until frame ceil(3001 / 1000) x 1000 = 4000: the whole run
    (["env=ToyHazard-v0", "preset=toy", "collector.frames_per_batch=1000",
      "collector.warmup_frames=3001"],
     r"collector.warmup_frames=3001 with collector.frames_per_batch=1000: random actions come "
     r"in whole batches, up to frame 4000 >= frames=4000, so every action of the run would be "
     r"random; lower collector.warmup_frames to at most 3000"),
])
def test_configs_that_train_other_than_asked_are_rejected_before_building(
        overrides, message, monkeypatch, tmp_path):
    def fail(*args, **kwargs):
        raise AssertionError("an env was built before validation")

    monkeypatch.setattr(builders, "make_train_env", fail)
    with pytest.raises(ConfigError, match=message):
        make_trainer(compose_config(*overrides), tmp_path)


def test_the_last_warmup_batch_before_frames_leaves_one_policy_batch():
    plain = validate_config(compose_config("env=ToyHazard-v0", "preset=toy",
                                           "collector.frames_per_batch=1000",
                                           "collector.warmup_frames=3000"))
    # Random actions for frames 1-3000; updates (utd 1) after that batch and after the one
    # batch (frames 3001-4000) the policy collects.
    assert planned_updates(plain) == (2000, 2000)


@pytest.mark.parametrize("utd, updates", [(0.3, 57), (1.01 / 192, 1)])
def test_planned_updates_are_the_updates_a_run_makes(utd, updates, tmp_path):
    # Warm-up 40 < optim.batch_size 50: the first update follows the batch of frames 49-50, so
    # optim.utd counts frames 49-240, 192 of them: 0.3 x 192 = 57.6 updates, 1.01 x 1 = 1.
    config = compose_config("env=ToyHazard-v0", "frames=240", "collector.warmup_frames=40",
                            "collector.num_envs=2", "collector.frames_per_batch=2",
                            "optim.batch_size=50", f"optim.utd={utd}", "algo.hidden=[16,16]",
                            "algo.num_qvalue_nets=2", "eval.every_frames=0",
                            "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false")
    plain = validate_config(config)
    assert planned_updates(plain) == (updates, 192)
    assert run_and_close(Trainer(config, tmp_path)).updates == updates
