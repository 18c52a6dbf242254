"""Values the schema's types allow but the run cannot use are refused by validate_config,
before anything is built: seeds beyond what the RNGs take, task keywords the env's constructor
does not know or refuses, and sizes that cannot fit in the machine's memory."""

from pathlib import Path

import pytest
from toy_run import compose_config

from coxq_torchrl.configs.schema import MAX_SEED
from coxq_torchrl.trainers import ConfigError, Trainer, builders, validate_config
from coxq_torchrl.utils import seeding

REPO = Path(__file__).resolve().parents[1]
TOY = ["env=ToyHazard-v0", "preset=toy"]


@pytest.fixture
def no_env_built(monkeypatch):
    """Fail the test if the trainer gets as far as building an env."""

    def fail(*args, **kwargs):
        raise AssertionError("an env was built before validation")

    monkeypatch.setattr(builders, "make_train_env", fail)


# ---------------------------------------------------------------------------- seed
def test_the_seed_bound_is_seed_everythings():
    assert MAX_SEED == seeding._MAX_SEED == 2**32 - 1
    assert validate_config(compose_config(*TOY, f"seed={MAX_SEED}"))["seed"] == MAX_SEED


@pytest.mark.parametrize("seed", [2**32, -1])
def test_a_seed_outside_32_bits_is_refused_before_building(seed, no_env_built, tmp_path):
    with pytest.raises(ConfigError, match=rf"config key 'seed' must be an integer in "
                                          rf"\[0, 4294967295\], got {seed}\."):
        Trainer(compose_config(*TOY, f"seed={seed}"), tmp_path)


# ---------------------------------------------------------------------------- env.kwargs
@pytest.mark.parametrize("override", [
    "env.kwargs={hazard_radius:0.3}",   # the form the env configs' comments show
    "+env.kwargs.hazard_radius=0.3",
    "env.kwargs.hazard_radius=0.3",
])
def test_env_kwargs_overrides_compose(override):
    plain = validate_config(compose_config(*TOY, override))
    assert plain["env"]["kwargs"] == {"hazard_radius": 0.3}


def test_a_dict_override_merges_into_the_env_configs_kwargs():
    plain = validate_config(compose_config("env=SafetyPointGoal1-v0",
                                           "env.kwargs={timestep:0.002}"))
    assert plain["env"]["kwargs"] == {"fixed_layout": True, "layout_seed": 0, "timestep": 0.002}


def test_only_env_kwargs_is_open():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=r"Could not override 'env.foo'"):
        compose_config(*TOY, "env.foo=1")


@pytest.mark.parametrize("overrides, message", [
    (["+env.kwargs.foo=1"],
     r"config key 'env.kwargs' \(\{'foo': 1\}\): ToyHazard-v0 has no task keyword argument "
     r"'foo'; it accepts \['hazard_radius', 'horizon', 'start_noise'\]\."),
    (["env.kwargs={foo:1,bar:2}"],
     r"ToyHazard-v0 has no task keyword arguments 'bar', 'foo'; it accepts"),
    # make_env's own arguments come from the config (seed, device, collector.num_envs).
    (["+env.kwargs.seed=3"], r"no task keyword argument 'seed'"),
    (["+env.kwargs.hazard_radius=5"],
     r"config key 'env.kwargs' \(\{'hazard_radius': 5\}\): hazard_radius must be in "
     r"\(0.0, 0.7\], got 5.0. A wider disk reaches the start positions .* beyond 2.12 the "
     r"whole arena, where every step costs 1 and no policy can meet the cost limit\."),
    (["+env.kwargs.hazard_radius=0"], r"hazard_radius must be in \(0.0, 0.7\], got 0.0\.$"),
    (["+env.kwargs.start_noise=-1"], r"start_noise must be in \[0.0, 0.2\], got -1.0"),
])
def test_toy_kwargs_are_checked_by_its_constructor_before_building(overrides, message,
                                                                  no_env_built, tmp_path):
    with pytest.raises(ConfigError, match=message):
        Trainer(compose_config(*TOY, *overrides), tmp_path)


@pytest.mark.parametrize("env, override, message", [
    # names read from SafeNavigationEnv's signature (robot, task, level fixed by the id)
    ("SafetyPointGoal1-v0", "+env.kwargs.level=2",
     r"SafetyPointGoal1-v0 has no task keyword argument 'level'; it accepts \['disable_env_"
     r"checker', 'fixed_layout', 'height', 'layout_rng', 'layout_seed', 'render_mode', "
     r"'timestep', 'width'\]"),
    ("SafetyPointGoal1-v0", "env.kwargs.timestep=-1",
     r"timestep must be a number of seconds in \(0, 0.05\]"),
    # the MuJoCo constructors take **kwargs: one copy is built, its refusal is the message
    ("SafetyHopperVelocity-v1", "+env.kwargs.foo=1",
     r"invalid task keyword arguments \['foo'\]: .*unexpected keyword argument 'foo'"),
    ("SafeCheetahRun-dmc", "+env.kwargs.frame_skip=2",
     r"SafeCheetahRun-dmc has no task keyword argument 'frame_skip'; it accepts none"),
    # not built (a SMARTS simulation): the names come from SmartsDrivingEnv and the scenario
    ("SmartsIntersection-v0", "+env.kwargs.leader_speed=3",
     r"no task keyword argument 'leader_speed'; it accepts \['cache_dir', 'cost_value', "
     r"'goal_bonus', 'log_dir', 'traffic_rate'\]"),
    ("SmartsIntersection-v0", "+env.kwargs.max_episode_steps=100",
     r"no task keyword argument 'max_episode_steps'"),
])
def test_other_families_check_their_kwargs(env, override, message):
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config(f"env={env}", override))


def test_every_task_lists_or_builds_its_kwargs():
    """No task of the package leaves its keyword arguments unchecked (tests register tasks of
    their own, family "test", that need not say)."""
    from coxq_torchrl.envs import available_envs, get_task

    tasks = [get_task(name) for name in available_envs()]
    for task in tasks:
        if task.family != "test":
            assert task.accepted_kwargs is not None or task.cheap_build, task.name
    assert sum(task.family != "test" for task in tasks) >= 30


# ---------------------------------------------------------------------------- memory
SMALL = [*TOY, "frames=1000", "collector.warmup_frames=100", "collector.num_envs=2",
         "collector.frames_per_batch=4", "eval.every_frames=100", "eval.episodes=2",
         "optim.batch_size=8", "algo.hidden=[4]", "algo.num_qvalue_nets=2",
         "algo.num_quantiles=3", "algo.top_quantiles_to_drop_per_net=1",
         "algo.bottom_cost_quantiles_to_drop_per_net=0"]


def test_toy_transition_bytes_from_its_specs():
    from coxq_torchrl.configs.memory import EnvSizes, env_sizes
    from coxq_torchrl.envs import make_env

    # observation and next observation 2 x 6 float32, action 2 float32, reward and cost
    # float32, done and terminated bool: 48 + 8 + 4 + 4 + 2 = 66 bytes
    assert EnvSizes.from_env(make_env("ToyHazard-v0")) == EnvSizes(6, 2, 66)
    assert env_sizes("ToyHazard-v0", {}) == EnvSizes(6, 2, 66)
    # a task not built while validating (SMARTS) gets the 1-d lower bound
    assert env_sizes("SmartsTJunction-v0", {}) == EnvSizes(1, 1, 22)


def test_estimate_memory_of_a_small_config_by_hand():
    from coxq_torchrl.configs.memory import env_sizes, estimate_memory, mlp_parameters

    plain = validate_config(compose_config(*SMALL))
    sizes = env_sizes("ToyHazard-v0", {})
    est = estimate_memory(plain, sizes)
    assert sizes.transition_bytes == 66
    assert (est.replay, est.collector, est.evaluation) == (1000 * 66, 4 * 66, 2 * 50 * 66)
    assert mlp_parameters(6, [4], 4) == 6 * 4 + 4 + 4 * 4 + 4 == 48
    # actor 48, four critics of 8*4+4 + 4*3+3 = 51: 4 x (48 + 204) trainable + 204 targets
    assert est.networks == 1212 * 4
    # closed form, float64: reward 8 x (4 x 2*(3-1) + 12 x 2*3), cost 8 x (4 x 2*3 + 12 x 2*3)
    assert est.quantile_loss == (704 + 768) * 8
    assert est.in_memory == 264 + 6600 + 4848 + 11776 + 66000


@pytest.mark.parametrize("algo", ["coxq", "sac_lag", "cal", "cppo_pid"])
def test_the_network_estimate_counts_what_the_trainer_builds(algo, tmp_path):
    """Parameters, gradients and Adam moments of everything optimised, and the targets."""
    from coxq_torchrl.configs.memory import env_sizes, estimate_memory

    overrides = [*TOY, f"algo={algo}", "algo.hidden=[16,8]", "logger.backend=",
                 "eval.every_frames=0"]
    if algo == "cppo_pid":
        overrides += ["collector.warmup_frames=0", "collector.frames_per_batch=128"]
    from coxq_torchrl.trainers.on_policy import make_trainer

    trainer = make_trainer(compose_config(*overrides), tmp_path)
    try:
        trainable = sum(p.numel() for o in trainer.optimizers.values()
                        for g in o.param_groups for p in g["params"])
        targets = sum(b.numel() for n, b in trainer.loss.named_buffers()
                      if n.startswith("target_"))
        est = estimate_memory(trainer.cfg, env_sizes("ToyHazard-v0", {}))
        built = (4 * trainable + targets) * 4
        # the estimate leaves out the scalars (log alpha, the multiplier): 4 floats each
        assert 0 <= built - est.networks <= 2 * 4 * 4
        if algo != "cppo_pid":
            stored = {"observation", "action", ("next", "observation"), ("next", "reward"),
                      ("next", "cost"), ("next", "done"), ("next", "terminated")}
            assert set(trainer.loss.in_keys) == stored  # what transition_bytes counts
    finally:
        trainer.close()


def test_the_machine_memory_is_the_bound(monkeypatch):
    from coxq_torchrl.configs import memory

    plain = validate_config(compose_config(*SMALL))
    need = memory.check_memory(plain).in_memory
    monkeypatch.setattr(memory, "machine_memory_bytes", lambda: need)
    memory.check_memory(plain)
    monkeypatch.setattr(memory, "machine_memory_bytes", lambda: need - 1)
    with pytest.raises(ConfigError, match=r"the run needs at least 8.33e-05 GiB of memory, "
                                          r"this machine has 8.33e-05 GiB: replay"):
        memory.check_memory(plain)


def test_machine_memory_is_the_physical_memory():
    import os

    from coxq_torchrl.configs.memory import machine_memory_bytes

    assert machine_memory_bytes() == os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


@pytest.mark.parametrize("overrides, message", [
    (["frames=1000000000000"],
     r"the run needs at least 61,467 GiB of memory, this machine has [\d.,]+ GiB: replay "
     r"61,467 GiB \(replay.size or frames x 66 bytes per transition\); .* The largest part "
     r"is the replay: lower its keys, or keep it on disk with replay.memmap=true\."),
    (["frames=1000000000000", "replay.memmap=true"],
     r"replay.memmap=true: the replay needs at least 61,467 GiB on disk \(replay.size or "
     r"frames x 66 bytes per transition\), .* has [\d.,]+ GiB free; lower replay.size\."),
    # 4 x (actor 2,500,600,004 + 4 critics of 2,501,750,025) + targets: 60.04e9 floats
    (["algo.hidden=[50000,50000]"],
     r"at least 224 GiB of memory.*: networks 224 GiB \(algo.hidden.*The largest part is the "
     r"networks: lower its keys\.$"),
    # 10**9 copies x 50 steps x 66 bytes
    (["eval.episodes=1000000000"],
     r"evaluation 3,073 GiB \(eval.episodes x env.horizon steps x 66 bytes\)"),
    (["collector.num_envs=1000000000", "collector.frames_per_batch=1000000000"],
     r"collector.num_envs=1000000000 > frames=4000: one step of every env copy would already "
     r"collect more transitions than the whole run; use collector.num_envs <= frames\."),
])
def test_sizes_that_cannot_fit_are_refused_before_building(overrides, message, no_env_built,
                                                          tmp_path, monkeypatch):
    from coxq_torchrl.configs import memory

    monkeypatch.setattr(memory, "machine_memory_bytes", lambda: 64 * 2**30)
    with pytest.raises(ConfigError, match=message):
        Trainer(compose_config(*TOY, *overrides), tmp_path)


def test_the_quantile_loss_estimate_follows_the_path_that_runs(monkeypatch):
    # 20,000 quantiles per critic (2 critics, 40,000 kept atoms at most per signal). The
    # pairwise reference would hold 2 signals x 128 x 2 x 20000 x 40000 float32 (1,526 GiB);
    # the closed form (the default) keeps float64 work arrays of 128 x (4 x 40000 + 12 x 40000)
    # numbers per signal, about 1.2 GiB in all, and such a run does train (measured: 2.1 GiB
    # peak for the whole process on the toy task).
    from coxq_torchrl.configs import memory
    from coxq_torchrl.kernels import use_kernels

    monkeypatch.setattr(memory, "machine_memory_bytes", lambda: 64 * 2**30)
    big = compose_config(*TOY, "algo.num_quantiles=20000")
    plain = validate_config(big)
    est = memory.estimate_memory(plain, memory.EnvSizes(6, 2, 66))
    assert 1.0 * 2**30 < est.quantile_loss < 1.3 * 2**30
    with use_kernels(False), pytest.raises(
        ConfigError, match=r"quantile loss 1,52\d GiB \(optim.batch_size, algo.num_qvalue_nets, "
                           r"algo.num_quantiles\).*The largest part is the quantile loss"):
        validate_config(big)


# ---------------------------------------------------------------------------- sweep
def test_the_sweep_pre_check_lists_a_seed_out_of_range(tmp_path):
    import os
    import subprocess
    import sys

    sweep = tmp_path / "sweep"
    args = ["-m", *TOY, "frames=120", "collector.warmup_frames=40", "optim.batch_size=16",
            "eval.every_frames=0", "progress_bar=false", "logger.backend=",
            "seed=0,4294967296", "+env.kwargs.hazard_radius=0.3,5", f"hydra.sweep.dir={sweep}"]
    proc = subprocess.run([sys.executable, str(REPO / "train_coxq.py"), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 1
    err = proc.stderr
    assert "invalid config in 3 of 4 sweep jobs, none started" in err
    assert ("job 1 (seed=0 +env.kwargs.hazard_radius=5): config key 'env.kwargs' "
            "({'hazard_radius': 5}): hazard_radius must be in (0.0, 0.7], got 5.0.") in err
    assert ("job 2 (seed=4294967296 +env.kwargs.hazard_radius=0.3): config key 'seed' must be "
            "an integer in [0, 4294967295], got 4294967296.") in err
    assert "Traceback" not in err
    assert not [p for p in sweep.glob("*") if p.is_dir()], "no job ran"
