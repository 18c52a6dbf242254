"""The structured schema (coxq_torchrl/configs/schema.py): hydra refuses wrong types while
composing, a config given as a mapping goes through the same schema, keys with a default may be
left out of the YAML, and the sections read by one loss are required with it and absent
otherwise."""

import copy

import pytest
from hydra.core.config_store import ConfigStore
from hydra.errors import ConfigCompositionException
from toy_run import compose_config

from coxq_torchrl.configs import CONFIG_DIR
from coxq_torchrl.configs.schema import SCHEMA_NAME, OptimConfig
from coxq_torchrl.trainers import ConfigError, validate_config
from coxq_torchrl.utils.devices import bf16_support


def test_config_yaml_extends_the_stored_schema():
    assert ConfigStore.instance().load(f"{SCHEMA_NAME}.yaml").node is not None
    defaults = (CONFIG_DIR / "config.yaml").read_text().split("defaults:")[1]
    assert defaults.split()[:2] == ["-", SCHEMA_NAME]


@pytest.mark.parametrize(
    "override, key, reason",
    [
        ("frames=abc", "frames", "Value 'abc' of type 'str' could not be converted to Integer"),
        ("frames=1e6", "frames", "could not be converted to Integer"),
        ("algo.hidden=[64,1.5]", "algo.hidden[1]", "could not be converted to Integer"),
        ("env.gamma=high", "env.gamma", "could not be converted to Float"),
        ("algo.exploration.budget.enabled=maybe", "algo.exploration.budget.enabled",
         "is not a valid bool"),
    ],
)
def test_hydra_refuses_a_wrong_type_while_composing(override, key, reason):
    with pytest.raises(ConfigCompositionException, match="Error merging override") as info:
        compose_config("env=ToyHazard-v0", override)
    cause = str(info.value.__cause__)
    assert reason in cause and f"full_key: {key}" in cause


def test_a_section_of_the_schema_cannot_be_deleted():
    with pytest.raises(ConfigCompositionException, match=r"~algo.pid"):
        compose_config("algo=cppo_pid", "~algo.pid")


def test_a_mapping_goes_through_the_same_schema():
    good = validate_config(compose_config("env=ToyHazard-v0", "preset=toy"))
    assert validate_config(good) == good
    bad = copy.deepcopy(good)
    bad["frames"] = "abc"
    with pytest.raises(ConfigError, match=r"config key 'frames': Value 'abc' of type 'str' "
                                          r"could not be converted to Integer"):
        validate_config(bad)
    bad = copy.deepcopy(good)
    bad["optim"]["momentum"] = 0.9
    with pytest.raises(ConfigError, match=r"unknown config key\(s\) \['optim.momentum'\]; valid "
                                          r"keys under optim: \['batch_size', 'compile'"):
        validate_config(bad)
    bad = copy.deepcopy(good)
    del bad["eval"]["episodes"]
    with pytest.raises(ConfigError, match=r"missing config key 'eval.episodes'"):
        validate_config(bad)


def test_a_section_its_loss_reads_is_required():
    plain = validate_config(compose_config("algo=cppo_pid", "env=ToyHazard-v0"))
    del plain["algo"]["pid"]
    with pytest.raises(ConfigError, match=r"missing config key 'algo.pid.kp'"):
        validate_config(plain)


def test_sections_of_other_losses_are_absent_or_rejected():
    plain = validate_config(compose_config())
    assert not {"cal", "ppo", "pid"} & set(plain["algo"])
    with pytest.raises(ConfigError, match=r"'algo.cal' is read only by algo.loss=cal, but "
                                          r"algo.loss='tqc_cost'"):
        validate_config(compose_config("algo.cal={num_cost_qvalue_nets: 8, ucb_k: 1.0}"))


def test_keys_with_a_default_may_be_left_out_of_the_yaml():
    plain = validate_config(compose_config())
    for name in ("precision", "cudagraphs"):
        plain["optim"].pop(name)
    optim = validate_config(plain)["optim"]
    assert (optim["precision"], optim["cudagraphs"]) == ("fp32", False)
    if bf16_support("cpu")[0]:
        bf16 = validate_config(compose_config("optim.precision=bf16"))
        assert bf16["optim"]["precision"] == "bf16"
    else:  # refused where the CPU would emulate bf16
        with pytest.raises(ConfigError, match=r"optim.precision=bf16 on device='cpu', which has "
                                              r"no native bf16 matrix units"):
            validate_config(compose_config("optim.precision=bf16"))
    with pytest.raises(ConfigError, match=r"config key 'optim.precision' must be one of "
                                          r"\['fp32', 'bf16'\], got 'fp16'"):
        validate_config(compose_config("optim.precision=fp16"))


def test_a_section_checks_its_keys_when_built():
    with pytest.raises(ConfigError, match=r"config key 'optim.tau' must be a finite number in "
                                          r"\(0, 1\], got 2.0"):
        OptimConfig(utd=1.0, batch_size=1, lr_actor=1.0, lr_critic=1.0, lr_alpha=1.0,
                    lr_lambda=1.0, tau=2.0, policy_delay=1, lambda_frozen_updates=0,
                    compile=False)

