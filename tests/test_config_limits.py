"""Values the schema's types allow but the run cannot use are refused by validate_config,
before anything is built: seeds beyond what the RNGs take, task keywords the env's constructor
does not know or refuses, and sizes that cannot fit in the machine's memory."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from coxq_torchrl.configs.schema import MAX_SEED
from coxq_torchrl.trainers import ConfigError, Trainer, builders, validate_config
from coxq_torchrl.utils import seeding

REPO = Path(__file__).resolve().parents[1]
TOY = ["env=ToyHazard-v0", "preset=toy"]


def cfg(*overrides):
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        return compose("config", list(overrides))


@pytest.fixture
def no_env_built(monkeypatch):
    """Fail the test if the trainer gets as far as building an env."""

    def fail(*args, **kwargs):
        raise AssertionError("an env was built before validation")

    monkeypatch.setattr(builders, "make_train_env", fail)


# ---------------------------------------------------------------------------- seed
def test_the_seed_bound_is_seed_everythings():
    assert MAX_SEED == seeding._MAX_SEED == 2**32 - 1
    assert validate_config(cfg(*TOY, f"seed={MAX_SEED}"))["seed"] == MAX_SEED


@pytest.mark.parametrize("seed", [2**32, -1])
def test_a_seed_outside_32_bits_is_refused_before_building(seed, no_env_built, tmp_path):
    with pytest.raises(ConfigError, match=rf"config key 'seed' must be an integer in "
                                          rf"\[0, 4294967295\], got {seed}\."):
        Trainer(cfg(*TOY, f"seed={seed}"), tmp_path)


# ---------------------------------------------------------------------------- env.kwargs
@pytest.mark.parametrize("override", [
    "env.kwargs={hazard_radius:0.3}",   # the form the env configs' comments show
    "+env.kwargs.hazard_radius=0.3",
    "env.kwargs.hazard_radius=0.3",
])
def test_env_kwargs_overrides_compose(override):
    plain = validate_config(cfg(*TOY, override))
    assert plain["env"]["kwargs"] == {"hazard_radius": 0.3}


def test_a_dict_override_merges_into_the_env_configs_kwargs():
    plain = validate_config(cfg("env=SafetyPointGoal1-v0", "env.kwargs={timestep:0.002}"))
    assert plain["env"]["kwargs"] == {"fixed_layout": True, "layout_seed": 0, "timestep": 0.002}


def test_only_env_kwargs_is_open():
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=r"Could not override 'env.foo'"):
        cfg(*TOY, "env.foo=1")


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
        Trainer(cfg(*TOY, *overrides), tmp_path)


@pytest.mark.parametrize("env, override, message", [
    # names read from SafeNavigationEnv's signature (robot, task, level fixed by the id)
    ("SafetyPointGoal1-v0", "+env.kwargs.level=2",
     r"SafetyPointGoal1-v0 has no task keyword argument 'level'; it accepts \['disable_env_"
     r"checker', 'fixed_layout', 'height', 'layout_seed', 'render_mode', 'timestep', 'width'\]"),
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
        validate_config(cfg(f"env={env}", override))


def test_every_task_lists_or_builds_its_kwargs():
    """No task leaves its keyword arguments unchecked."""
    from coxq_torchrl.envs import available_envs, get_task

    for name in available_envs():
        task = get_task(name)
        assert task.accepted_kwargs is not None or task.cheap_build, name
