"""coxq_torchrl._compat: the only place that reads private TorchRL / gymnasium attributes, and
what it reads still exists in the installed versions."""

import re
from pathlib import Path

import gymnasium
import torchrl
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import SerialEnv

from coxq_torchrl import _compat
from coxq_torchrl.collectors import make_replay_buffer
from coxq_torchrl.envs import make_env

PACKAGE = Path(__file__).resolve().parents[1] / "coxq_torchrl"
# Private attributes of TorchRL / gymnasium / hydra / OmegaConf / tqdm objects (attribute access
# or by name), and their private modules and names. A subclass's ``super()._x`` call to the
# hook it overrides is TorchRL's extension pattern (listed in _compat, tested below).
PRIVATE = re.compile(
    r"(?<!super\(\))\._(carrier|envs|storage|rng|target_names|sources|targets|apply|count|time"
    r"|get_node)\b"
    r"|['\"]_(carrier|envs|storage|elapsed_steps|has_reset)['\"]"
    r"|\b(hydra|torchrl|gymnasium|tqdm|omegaconf)(\.\w+)*\._\w"
    r"|from (torchrl|gymnasium|hydra|tqdm|omegaconf)[\w.]* import _"
)
# `self._env` of a TorchRL wrapper; the driving env's `_env` is its own attribute (its SMARTS env).
WRAPPED = re.compile(r"\._env\b|['\"]_env['\"]")
OWN_ENV_ATTRIBUTE = {PACKAGE / "envs" / "driving" / "env.py"}
# Envs written on EnvBase that keep their own torch.Generator as `self._rng` (EnvBase has none).
OWN_RNG = re.compile(r"\bself\._rng\b")
OWN_RNG_FILES = {
    PACKAGE / "envs" / "batched.py",
    PACKAGE / "envs" / "toy_hazard.py",
    *(PACKAGE / "envs" / "speed_limit").glob("*.py"),
}


def _private_access(path: Path, line: str) -> bool:
    if path in OWN_RNG_FILES:
        line = OWN_RNG.sub("self.rng", line)
    return bool(PRIVATE.search(line)) or (path not in OWN_ENV_ATTRIBUTE
                                          and bool(WRAPPED.search(line)))


def test_private_attributes_are_read_only_in_compat():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "_compat.py":
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if _private_access(path, line):
                offenders.append(f"{path.relative_to(PACKAGE)}:{number}: {line.strip()}")
    assert offenders == []


def test_checked_versions_are_the_installed_ones():
    major_minor = ".".join(torchrl.__version__.split(".")[:2])
    assert _compat.CHECKED_AGAINST["torchrl"].startswith(major_minor)
    assert _compat.CHECKED_AGAINST["gymnasium"].split(".")[0] == gymnasium.__version__[0]


def test_collector_carrier_round_trip():
    env = make_env("ToyHazard-v0", num_envs=2, seed=0)
    collector = Collector(env, None, frames_per_batch=4, total_frames=8)
    try:
        next(iter(collector))
        carrier = _compat.collector_carrier(collector)
        assert isinstance(carrier, TensorDictBase) and carrier.batch_size == (2,)
        _compat.set_collector_carrier(collector, carrier.clone())
        assert _compat.collector_carrier(collector) is not carrier
    finally:
        collector.shutdown()


def test_serial_env_copies_and_gymnasium_layers():
    env = make_env("SafetySwimmerVelocity-v1", num_envs=2, seed=0)
    try:
        base = env.base_env
        assert isinstance(base, SerialEnv)
        copies = _compat.serial_env_copies(base)
        assert len(copies) == 2
        gym_env = _compat.wrapped_env(copies[0])
        assert isinstance(gym_env, gymnasium.Env)
        env.rollout(3)
        counters = {}
        layer = gym_env
        while hasattr(layer, "env"):
            counters.update(_compat.gym_counters(layer))
            layer = layer.env
        assert counters["_elapsed_steps"] == 3 and counters["_has_reset"] is True
    finally:
        env.close()


def test_set_gym_counters_refuses_other_attributes():
    import pytest

    with pytest.raises(ValueError, match="not a gymnasium counter: '_np_random'"):
        _compat.set_gym_counters(object(), {"_np_random": None})


def test_replay_inner_storage():
    replay = make_replay_buffer(8, 2, keys=["observation"])
    replay.extend(make_env("ToyHazard-v0", num_envs=2).rollout(2))
    inner = _compat.replay_inner_storage(replay)
    assert isinstance(inner, TensorDictBase) and inner.batch_size == (8,)
    _compat.set_replay_inner_storage(replay, inner.clone())
    assert _compat.replay_inner_storage(replay) is not inner


def test_loss_base_members_exist_on_the_installed_tqc_loss():
    # TQCCostLoss subclasses TQCLoss and uses these protected members: each must still exist
    # on a plain TQCLoss of the installed TorchRL.
    import torch
    from torchrl.data import Bounded
    from torchrl.objectives import TQCLoss

    from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor

    actor = make_tanh_normal_actor(3, Bounded(-1, 1, (2,)), num_cells=[8])
    loss = TQCLoss(actor, make_quantile_critic(3, 2, 4, num_cells=[8]), num_qvalue_nets=2,
                   top_quantiles_to_drop_per_net=1)
    missing = [name for name in _compat.LOSS_BASE_MEMBERS if not hasattr(loss, name)]
    assert missing == []
    assert isinstance(loss._alpha, torch.Tensor)
    assert callable(_compat.vmap_func(loss.qvalue_network, (None, 0), randomness="error",
                                      pseudo_vmap=False))


def test_sampler_generator_is_the_buffers():
    import torch
    from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer

    generator = torch.Generator().manual_seed(0)
    with_gen = TensorDictReplayBuffer(storage=LazyTensorStorage(4), sampler=RandomSampler(),
                                      generator=generator)
    assert _compat.sampler_generator(with_gen.sampler) is generator
    without = TensorDictReplayBuffer(storage=LazyTensorStorage(4), sampler=RandomSampler())
    assert _compat.sampler_generator(without.sampler) is None


def test_target_updater_pairs_are_the_loss_parameters_and_their_targets():
    import torch
    from small_update import small_loss
    from torchrl.objectives import SoftUpdate

    loss = small_loss(4, 2, 5, 0)
    updater = SoftUpdate(loss, tau=0.5)
    pairs = _compat.target_updater_pairs(updater)
    assert len(pairs) == 2  # the reward and the cost critic ensembles
    for source, target in pairs:
        assert set(source.keys(True, True)) == set(target.keys(True, True))
        for key in source.keys(True, True):
            assert torch.equal(source[key], target[key]) and source[key] is not target[key]


def test_apply_to_module_converts_a_loss_module():
    import torch
    from small_update import small_loss

    loss = small_loss(4, 2, 5, 0)
    _compat.apply_to_module(loss, lambda t: t.double())
    assert {p.dtype for p in loss.parameters()} == {torch.float64}


def test_tqdm_time_and_omegaconf_node():
    import io

    from omegaconf import MISSING, OmegaConf
    from tqdm import tqdm

    bar = tqdm(total=3, file=io.StringIO())
    assert abs(_compat.tqdm_time(bar) - bar.start_t) < 60
    bar.close()
    config = OmegaConf.create({"kwargs": MISSING})
    node = _compat.omegaconf_node(config, "kwargs")
    assert OmegaConf.is_missing(config, "kwargs") and node._key() == "kwargs"


def test_basic_sweeper_jobs_in_launch_order():
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(["a=1,2", "b=x,y"])
    assert _compat.basic_sweeper_jobs(parsed) == [
        ["a=1", "b=x"], ["a=1", "b=y"], ["a=2", "b=x"], ["a=2", "b=y"]]


def test_wrapper_base_members_exist_on_the_installed_dmcontrol_wrapper():
    from torchrl.envs import DMControlWrapper

    missing = [n for n in _compat.WRAPPER_BASE_MEMBERS if not callable(getattr(DMControlWrapper,
                                                                               n, None))]
    assert missing == []
