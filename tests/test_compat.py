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
# Private attributes of TorchRL / gymnasium objects (attribute access or by name).
PRIVATE = re.compile(
    r"\._(carrier|envs|storage)\b|['\"]_(carrier|envs|storage|elapsed_steps|has_reset)['\"]"
)
# `self._env` of a TorchRL wrapper; the driving env's `_env` is its own attribute (its SMARTS env).
WRAPPED = re.compile(r"\._env\b")
OWN_ENV_ATTRIBUTE = {PACKAGE / "envs" / "driving" / "env.py"}


def test_private_attributes_are_read_only_in_compat():
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "_compat.py":
            continue
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if PRIVATE.search(line) or (path not in OWN_ENV_ATTRIBUTE and WRAPPED.search(line)):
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
