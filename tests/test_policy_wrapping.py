"""The trainer's collection policy: what it registers, and its CUDA-graph wrapper on the CPU."""

import warnings

import pytest
import torch
from conftest import coxq_loss_of
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from toy_run import compose_config

from coxq_torchrl.configs.validation import validate_config
from coxq_torchrl.modules import (
    COXExplorationModule,
    CudaGraphPolicy,
    cudagraph_policy,
)
from coxq_torchrl.trainers import builders


def compose_cfg(overrides=()):
    return validate_config(compose_config("env=ToyHazard-v0", "algo.hidden=[8]", "frames=20000",
                                          "collector.frames_per_batch=2", *overrides))


def _actor_and_loss(cfg):
    env = builders.make_train_env(cfg)
    try:
        actor, loss, _ = builders.make_loss(cfg, env, torch.device("cpu"))
    finally:
        env.close()
    return actor, loss


@pytest.mark.parametrize("workers, registered", [(0, False), (2, True)])
def test_make_policy_registers_the_critics_only_for_collector_workers(workers, registered):
    cfg = compose_cfg([f"collector.workers={workers}"])
    actor, loss = _actor_and_loss(cfg)
    policy = builders.make_policy(cfg, actor, loss)
    assert isinstance(policy, COXExplorationModule)  # device=cpu: never a CUDA graph
    assert policy.register_critics is registered and policy.loss is loss
    keys = set(policy.state_dict())
    assert {f"actor.{k}" for k in actor.state_dict()} <= keys
    assert any(k.startswith("loss.") for k in keys) is registered


@pytest.mark.parametrize("compile_policy", [False, True])
def test_make_policy_compiles_the_shift_with_collector_compile_policy(compile_policy):
    cfg = compose_cfg([f"collector.compile_policy={str(compile_policy).lower()}"])
    actor, loss = _actor_and_loss(cfg)
    policy = builders.make_policy(cfg, actor, loss)
    assert policy.compile_shift is compile_policy
    assert (policy._compiled is not None) is compile_policy


def _policy():
    # conftest's small loss at 8 hidden units, with the loss's default λ and CVaR fraction.
    loss = coxq_loss_of(hidden=[8], q_cost_limit=1.0, lambda_init=1.0, cvar_fraction=13 / 25)
    return COXExplorationModule(loss.actor_network, loss, mode="cox", delta=0.5)


def test_cudagraph_policy_without_cuda_runs_the_policy_and_keeps_its_interface():
    policy = _policy()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # CudaGraphModule warns that there is no CUDA
        wrapped = cudagraph_policy(policy, warmup=2)
    assert isinstance(wrapped, CudaGraphPolicy)
    assert (wrapped.in_keys, wrapped.out_keys) == (policy.in_keys, policy.out_keys)
    assert (wrapped.mode, wrapped.delta) == ("cox", 0.5)  # the wrapped policy's settings
    assert [id(p) for p in wrapped.parameters()] == [id(p) for p in policy.parameters()]
    td = TensorDict(observation=torch.randn(4, 3), batch_size=[4])
    for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
        with set_exploration_type(kind):
            torch.manual_seed(1)
            got = wrapped(td.clone())
            torch.manual_seed(1)
            expected = policy(td.clone())
        torch.testing.assert_close(got["action"], expected["action"])
        assert not got["action"].requires_grad
    with pytest.raises(ValueError, match="warmup must be an integer >= 1, got 0"):
        cudagraph_policy(policy, warmup=0)
