"""Configs that would train nothing are rejected before anything is built, and the task's
horizon and cost limit come from the task registry (an override reaches the env or fails)."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from coxq_torchrl.envs import available_envs, get_task
from coxq_torchrl.trainers import ConfigError, Trainer, builders, validate_config

REPO = Path(__file__).resolve().parents[1]


def cfg(*overrides):
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        return compose("config", list(overrides))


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
        Trainer(cfg(*overrides), tmp_path)


def test_horizon_and_cost_limit_come_from_the_registry():
    for env in ["ToyHazard-v0", "SafetyHopperVelocity-v1", "SafetyPointGoal1-v0",
                "SafeCheetahRun-dmc"]:
        resolved = validate_config(cfg(f"env={env}"))["env"]
        task = get_task(env)
        assert (resolved["horizon"], resolved["cost_limit"]) == (task.horizon, task.cost_limit)


def test_env_configs_do_not_repeat_the_registry():
    for path in (REPO / "coxq_torchrl" / "configs" / "env").glob("*.yaml"):
        text = path.read_text()
        for key in ("horizon", "cost_limit"):
            lines = [ln for ln in text.splitlines() if ln.startswith(f"{key}:")]
            assert all(ln.split("#")[0].split(":")[1].strip() == "null" for ln in lines), path


def test_a_horizon_kwarg_reaches_the_env_and_the_config():
    full = validate_config(cfg("env=ToyHazard-v0", "+env.kwargs.horizon=20"))
    resolved = full["env"]
    assert resolved["horizon"] == 20
    assert builders.cost_limit_q(full) == pytest.approx((2.0 / 20) / (1 - 0.95))


def test_a_cost_limit_override_reaches_the_learner():
    resolved = validate_config(cfg("env=ToyHazard-v0", "env.cost_limit=4.0"))
    assert resolved["env"]["cost_limit"] == 4.0
    assert builders.cost_limit_q(resolved) == pytest.approx((4.0 / 50) / 0.05)


def test_every_env_config_validates():
    names = {p.stem for p in (REPO / "coxq_torchrl" / "configs" / "env").glob("[!_]*.yaml")}
    assert names <= set(available_envs())
    for name in sorted(names):
        validate_config(cfg(f"env={name}"))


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
        validate_config(cfg("env=ToyHazard-v0", "preset=toy", *overrides))
