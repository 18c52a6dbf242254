"""TorchRL's SafetyGymnasiumWrapper + our adapter gives make_env's keys, shapes and dtypes.

No safety-gymnasium install is needed: a stand-in gymnasium env returns the same 6-tuple
``(obs, reward, cost, terminated, truncated, info)`` that Safety-Gymnasium's ``step`` does.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs import SerialEnv
from torchrl.envs.libs.safety_gymnasium import SafetyGymnasiumWrapper
from torchrl.envs.utils import check_env_specs

from coxq_torchrl.envs import adapt_safety_gymnasium, make_env


class SixTupleEnv(gym.Env):
    """Cost 1.0 when the first action component is positive; episodes of 4 steps."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float64)
    action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(3), {}

    def step(self, action):
        self.t += 1
        cost = float(action[0] > 0)  # float64 scalar, as Safety-Gymnasium returns
        obs = np.full(3, float(self.t))
        return obs, 0.5, cost, False, self.t >= 4, {}


def _adapted(num_envs=1):
    if num_envs == 1:
        return adapt_safety_gymnasium(SafetyGymnasiumWrapper(SixTupleEnv()))
    return adapt_safety_gymnasium(
        SerialEnv(num_envs, lambda: SafetyGymnasiumWrapper(SixTupleEnv()))
    )


def test_torchrl_wrapper_emits_float64_scalar_cost():
    # The raw form the adapter exists for; if TorchRL changes it, this test says so first.
    raw = SafetyGymnasiumWrapper(SixTupleEnv())
    spec = raw.observation_spec["cost"]
    assert spec.dtype == torch.float64 and spec.shape == ()


@pytest.mark.parametrize("num_envs", [1, 2])
def test_adapter_matches_make_env_contract(num_envs):
    env = _adapted(num_envs)
    check_env_specs(env)
    ours = make_env("SafetyHopperVelocity-v1", num_envs=num_envs)
    assert set(env.observation_spec.keys(True)) == set(ours.observation_spec.keys(True))
    for key in ("cost", "episode_cost", "episode_reward", "observation"):
        assert env.observation_spec[key].dtype == torch.float32
    assert env.observation_spec["cost"].shape == env.full_reward_spec["reward"].shape
    batch = (num_envs,) if num_envs > 1 else ()
    assert env.observation_spec["cost"].shape == (*batch, 1)


def test_adapter_cost_values_and_episode_sums():
    env = _adapted()
    td = env.reset()
    costs, ep_costs = [], []
    for a0 in [1.0, -1.0, 1.0, 1.0, 1.0, -1.0]:
        td["action"] = torch.tensor([a0, 0.0])
        stepped, td = env.step_and_maybe_reset(td)
        costs.append(stepped["next", "cost"].item())
        ep_costs.append(stepped["next", "episode_cost"].item())
    assert costs == [1.0, 0.0, 1.0, 1.0, 1.0, 0.0]
    # episode of 4 steps: running sums 1,1,2,3 then a new episode 1,1
    assert ep_costs == [1.0, 1.0, 2.0, 3.0, 1.0, 1.0]


def test_adapter_rejects_non_torchrl_env():
    with pytest.raises(TypeError, match="TorchRL EnvBase"):
        adapt_safety_gymnasium(SixTupleEnv())
