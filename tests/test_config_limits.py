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
