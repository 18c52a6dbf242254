"""make_env's argument handling, the gym-info cost path, and the seeding helper."""

import random

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import GymWrapper, ParallelEnv, SerialEnv, TransformedEnv

from coxq_torchrl.envs import CostInfoReader, available_envs, make_env, safe_env_transforms
from coxq_torchrl.utils import seed_everything


def test_unknown_name_lists_valid_names():
    with pytest.raises(ValueError, match="unknown env name 'Nope-v0'") as err:
        make_env("Nope-v0")
    for name in available_envs():
        assert name in str(err.value)


@pytest.mark.parametrize("num_envs", [0, -2, 1.5, True])
def test_invalid_num_envs(num_envs):
    with pytest.raises(ValueError, match=f"num_envs must be an integer >= 1, got {num_envs!r}"):
        make_env("SafetyHopperVelocity-v1", num_envs=num_envs)


def test_bad_task_kwarg_names_the_task():
    with pytest.raises(ValueError, match="SafetyHopperVelocity-v1.*not_a_kwarg"):
        make_env("SafetyHopperVelocity-v1", not_a_kwarg=1)
    # batched: rejected before any copy is built in a worker
    with pytest.raises(ValueError, match="not_a_kwarg"):
        make_env("SafetyHopperVelocity-v1", num_envs=2, parallel=True, not_a_kwarg=1)


def test_task_kwargs_reach_the_task():
    env = make_env("SafetyHopperVelocity-v1", ctrl_cost_weight=0.5)
    assert env.base_env._env.unwrapped._ctrl_cost_weight == 0.5


def test_batched_kinds():
    serial = make_env("SafetySwimmerVelocity-v1", num_envs=2)
    assert isinstance(serial.base_env, SerialEnv) and serial.batch_size == (2,)
    par = make_env("SafetySwimmerVelocity-v1", num_envs=2, parallel=True, seed=0)
    try:
        assert isinstance(par.base_env, ParallelEnv)
        td = par.rollout(3)
        assert td["next", "cost"].shape == (2, 3, 1)
    finally:
        par.close()


def test_batched_members_get_distinct_seeds():
    env = make_env("SafetyHopperVelocity-v1", num_envs=2, seed=0)
    obs = env.reset()["observation"]
    assert not torch.equal(obs[0], obs[1])


class _NoCostEnv(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        return np.zeros(2), {}

    def step(self, action):
        return np.zeros(2), 0.0, False, False, {"not_cost": 1.0}


def test_gym_env_without_info_cost_is_a_key_error():
    env = GymWrapper(_NoCostEnv()).set_info_dict_reader(CostInfoReader())
    with pytest.raises(KeyError, match="'cost'.*info dict"):
        TransformedEnv(env, safe_env_transforms()).reset()


def test_seed_everything_seeds_all_rngs():
    seed_everything(11)
    a = (random.random(), np.random.rand(), torch.rand(()).item())
    seed_everything(11)
    b = (random.random(), np.random.rand(), torch.rand(()).item())
    assert a == b


def test_seed_everything_seeds_the_env():
    env = make_env("SafetyHopperVelocity-v1")
    seed_everything(4, env)
    a = env.reset()["observation"]
    seed_everything(4, env)
    assert torch.equal(a, env.reset()["observation"])


@pytest.mark.parametrize("seed", [-1, 2**32, 1.0, "3", None])
def test_seed_everything_rejects_bad_seeds(seed):
    with pytest.raises(ValueError, match="seed must be an integer"):
        seed_everything(seed)
