"""CostSignal and EpisodeSum on a hand-scripted env whose costs and episode ends are known."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.utils import check_env_specs

from coxq_torchrl.transforms import CostSignal, EpisodeSum


class ScriptedCostEnv(EnvBase):
    """Cost ``t % 2`` (float64 scalar, like Safety-Gymnasium) and reward ``t`` at step t.

    Env ``b`` of the batch ends its episode after ``3 + b`` steps, so batch members reset at
    different times.
    """

    def __init__(self, batch_size=(), emit_cost=True, cost_shape=()):
        super().__init__(batch_size=batch_size)
        self.emit_cost = emit_cost
        self.cost_shape = tuple(cost_shape)
        bs = self.batch_size
        self.observation_spec = Composite(
            obs=Unbounded((*bs, 1)),
            cost=Unbounded((*bs, *self.cost_shape), dtype=torch.float64),
            shape=bs,
        )
        self.action_spec = Bounded(-1, 1, (*bs, 1))
        self.reward_spec = Unbounded((*bs, 1))
        self.t = torch.zeros(bs, dtype=torch.long)
        self.length = 3 + torch.arange(bs.numel()).reshape(bs)

    def _reset(self, td):
        reset = None if td is None else td.get("_reset", None)
        if reset is None:
            self.t.zero_()
        else:
            self.t[reset.reshape(self.batch_size)] = 0
        out = TensorDict(obs=self.t.unsqueeze(-1).float(), batch_size=self.batch_size)
        if self.emit_cost:
            out["cost"] = torch.zeros((*self.batch_size, *self.cost_shape), dtype=torch.float64)
        return out

    def _step(self, td):
        self.t += 1
        done = (self.t >= self.length).unsqueeze(-1)
        out = TensorDict(
            obs=self.t.unsqueeze(-1).float(),
            reward=self.t.unsqueeze(-1).float(),
            done=done,
            terminated=done.clone(),
            batch_size=self.batch_size,
        )
        if self.emit_cost:
            cost = (self.t % 2).double()
            cost = cost.reshape(tuple(self.batch_size) + (1,) * len(self.cost_shape))
            out["cost"] = cost.expand(tuple(self.batch_size) + self.cost_shape).clone()
        return out

    def _set_seed(self, seed):
        return seed


def _wrap(env):
    return TransformedEnv(env, CostSignal())


@pytest.mark.parametrize("batch", [(), (3,)])
def test_cost_signal_casts_and_reshapes_like_reward(batch):
    env = _wrap(ScriptedCostEnv(batch_size=batch))
    check_env_specs(env)
    assert env.observation_spec["cost"].shape == env.full_reward_spec["reward"].shape
    assert env.observation_spec["cost"].dtype == torch.float32
    td = env.rollout(3, break_when_any_done=False)
    assert td["next", "cost"].dtype == torch.float32
    assert td["next", "cost"].shape == td["next", "reward"].shape
    assert td["cost"].shape == td["next", "reward"].shape  # the reset entry too
    # step t costs t % 2: steps 1, 2, 3 -> 1, 0, 1 (batch member 0 restarts after step 3)
    assert td["next", "cost"][..., 0].reshape(-1, 3)[0].tolist() == [1.0, 0.0, 1.0]


def test_cost_signal_accepts_cost_with_trailing_dim():
    env = _wrap(ScriptedCostEnv(batch_size=(2,), cost_shape=(1,)))
    td = env.rollout(2)
    assert td["next", "cost"].shape == (2, 2, 1)


def test_cost_signal_rejects_a_cost_that_is_not_one_per_reward():
    env = _wrap(ScriptedCostEnv(cost_shape=(2,)))
    with pytest.raises(ValueError, match=r"shape \(2,\).*reward's shape"):
        env.reset()


def test_missing_cost_in_spec_is_a_key_error():
    base = ScriptedCostEnv()
    del base.observation_spec["cost"]
    with pytest.raises(KeyError, match="'cost'"):
        _ = _wrap(base).observation_spec


def test_missing_cost_in_step_output_is_a_key_error():
    base = ScriptedCostEnv()
    env = _wrap(base)
    td = env.reset()
    base.emit_cost = False
    with pytest.raises(KeyError, match="'cost'.*step output"):
        env.rand_step(td)
    with pytest.raises(KeyError, match="'cost'.*reset output"):
        env.reset()


def test_cost_signal_custom_key():
    base = ScriptedCostEnv()
    env = TransformedEnv(base, CostSignal(cost_key="hazard"))
    with pytest.raises(KeyError, match="'hazard'"):
        _ = env.observation_spec


def test_episode_sum_hand_computed_with_staggered_resets():
    env = TransformedEnv(ScriptedCostEnv(batch_size=(2,)), CostSignal())
    env.append_transform(EpisodeSum())
    check_env_specs(env)
    # Member 0 has episodes of 3 steps, member 1 of 4; the rollout auto-resets each when done.
    td = env.rollout(8, break_when_any_done=False)
    ep_cost = td["next", "episode_cost"][..., 0]
    ep_rew = td["next", "episode_reward"][..., 0]
    # member 0: t = 1,2,3 | 1,2,3 | 1,2 ; cost t%2, reward t
    assert ep_cost[0].tolist() == [1, 1, 2, 1, 1, 2, 1, 1]
    assert ep_rew[0].tolist() == [1, 3, 6, 1, 3, 6, 1, 3]
    # member 1: t = 1,2,3,4 | 1,2,3,4
    assert ep_cost[1].tolist() == [1, 1, 2, 2, 1, 1, 2, 2]
    assert ep_rew[1].tolist() == [1, 3, 6, 10, 1, 3, 6, 10]
    # the root (pre-step) entry is zero at the first step of every episode
    assert td["episode_cost"][0, 3].item() == 0.0 and td["episode_cost"][1, 4].item() == 0.0
    assert td["next", "episode_cost"].dtype == torch.float32


def test_episode_sum_unknown_key_is_an_error():
    env = TransformedEnv(ScriptedCostEnv(), CostSignal())
    env.append_transform(EpisodeSum(in_keys=["nope"], out_keys=["episode_nope"]))
    with pytest.raises(KeyError, match="'nope'"):
        _ = env.observation_spec


def test_episode_sum_needs_matching_keys():
    with pytest.raises(ValueError, match="one out_key per in_key"):
        EpisodeSum(in_keys=["reward", "cost"], out_keys=["episode_reward"])
