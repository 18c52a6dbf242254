"""Behaviour of the speed-limit CMDPs ``SpeedLimit*-v0`` (coxq_torchrl.envs.speed_limit)."""

from __future__ import annotations

import doctest
import importlib
import math
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs, step_mdp
from toy_run import compose_config, run_and_close

from coxq_torchrl.configs.validation import validate_config
from coxq_torchrl.envs import (
    SpeedLimit1DEnv,
    SpeedLimit2DEnv,
    SpeedLimitChainEnv,
    available_envs,
    get_task,
    make_env,
)
from coxq_torchrl.envs import speed_limit as speed_limit_module
from coxq_torchrl.envs.state import get_env_state, set_env_state
from coxq_torchrl.trainers import Trainer

torch.set_num_threads(1)

REPO = Path(__file__).resolve().parents[1]

# The tasks' constants, written out here rather than read from the classes, so that a change
# to the physics, the reward or the benchmark constants is caught.
DT, THRUST, DRAG = 0.1, 1.0, 0.5
LIMIT, CTRL = 1.0, 0.1
HORIZON, COST_LIMIT = 200, 5.0
WIND_RHO, WIND_SCALE = 0.98, 0.25
SPRING, SPRING_DAMPING = 1.0, 0.1

CLASSES = {
    "SpeedLimit1D-v0": SpeedLimit1DEnv,
    "SpeedLimit2D-v0": SpeedLimit2DEnv,
    "SpeedLimitChain-v0": SpeedLimitChainEnv,
}
NAMES = list(CLASSES)
DIMS = {  # (observation, action)
    "SpeedLimit1D-v0": (1, 1),
    "SpeedLimit2D-v0": (4, 2),
    "SpeedLimitChain-v0": (11, 6),
}


def _at_state(env, **dynamics: torch.Tensor) -> TensorDictBase:
    """Reset ``env``, then overwrite its dynamics state; the returned td is ready to step."""
    td = env.reset()
    state = env.get_state()
    state["dynamics"] = dynamics
    env.set_state(state)
    return td


def _constant(action: list[float]):
    def policy(td: TensorDictBase) -> TensorDictBase:
        shape = (*td.batch_size, len(action))
        return td.set("action", torch.tensor(action).expand(shape).clone())

    return policy


# ----------------------------------------------------------------------------- specs, registry


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("batch_size", [[], [8]])
def test_check_env_specs_raw(name, batch_size):
    check_env_specs(CLASSES[name](batch_size=batch_size, seed=0))


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("num_envs", [1, 8])
def test_check_env_specs_make_env(name, num_envs):
    env = make_env(name, num_envs=num_envs, seed=0)
    assert env.batch_size == (torch.Size([num_envs]) if num_envs > 1 else torch.Size([]))
    check_env_specs(env)


@pytest.mark.parametrize("name", NAMES)
def test_spec_shapes_and_dtypes(name):
    obs_dim, act_dim = DIMS[name]
    env = CLASSES[name](batch_size=[3])
    assert env.observation_spec["observation"].shape == (3, obs_dim)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.observation_spec["cost"].shape == (3, 1)
    assert env.observation_spec["cost"].dtype == torch.float32
    assert env.reward_spec.shape == (3, 1) and env.reward_spec.dtype == torch.float32
    assert env.action_spec.shape == (3, act_dim)
    assert (env.action_spec.space.low == -1).all() and (env.action_spec.space.high == 1).all()
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (3, 1)
        assert env.full_done_spec[key].dtype == torch.bool


def test_chain_size_follows_num_masses():
    env = SpeedLimitChainEnv(batch_size=[2], num_masses=3)
    assert env.action_spec.shape == (2, 3)
    assert env.observation_spec["observation"].shape == (2, 5)
    check_env_specs(env)


@pytest.mark.parametrize("name", NAMES)
def test_registry_entry(name):
    task = get_task(name)
    assert task.family == "speed_limit" and task.native_batch
    assert (task.horizon, task.episode_cost_limit) == (HORIZON, COST_LIMIT)
    assert name in available_envs("speed_limit")


def test_docstring_examples():
    prefix = speed_limit_module.__name__ + "."
    names = [speed_limit_module.__name__] + [
        m.name for m in pkgutil.iter_modules(speed_limit_module.__path__, prefix)
    ]
    for name in names:
        result = doctest.testmod(importlib.import_module(name), verbose=False)
        assert result.failed == 0, name
    # Every task class carries its own runnable example.
    base = speed_limit_module.SpeedLimitEnv
    classes = (SpeedLimit1DEnv, SpeedLimit2DEnv, SpeedLimitChainEnv, base)
    for cls in classes:
        assert doctest.DocTestFinder().find(cls)[0].examples, cls.__name__


# ----------------------------------------------------------------------------- dynamics


def test_1d_dynamics_by_hand():
    env = SpeedLimit1DEnv(seed=0)
    td = _at_state(env, v=torch.tensor([0.3]))
    actions = [0.5, -1.0, 1.0, 3.0]  # the last one is clipped to 1
    v = 0.3
    for a in actions:
        td = env.step(td.set("action", torch.tensor([a])))
        clipped = max(-1.0, min(1.0, a))
        v = v + DT * (THRUST * clipped - DRAG * v)
        assert td["next", "observation"].item() == pytest.approx(v, abs=1e-6)
        expected_reward = v - CTRL * clipped**2
        assert td["next", "reward"].item() == pytest.approx(expected_reward, abs=1e-6)
        assert td["next", "cost"].item() == 0.0
        td = step_mdp(td)
    # 0.3 -> 0.335 -> 0.21825 -> 0.3073375 -> 0.391970625
    assert v == pytest.approx(0.391970625)


def test_1d_full_throttle_trajectory_and_cost():
    env = SpeedLimit1DEnv(batch_size=[2], start_noise=0.0, seed=0)
    td = env.rollout(HORIZON, _constant([1.0]))
    # v_t = (THRUST / DRAG) (1 - (1 - DRAG DT)^t) from rest
    expected = [2.0 * (1.0 - 0.95**t) for t in range(1, HORIZON + 1)]
    torch.testing.assert_close(
        td["next", "observation"][0, :, 0], torch.tensor(expected), atol=1e-5, rtol=0
    )
    first_above = next(t for t, v in enumerate(expected, 1) if v > LIMIT)
    assert first_above == 14
    cost = td["next", "cost"][0, :, 0]
    assert cost[: first_above - 1].sum() == 0 and (cost[first_above - 1 :] == 1).all()
    assert td["next", "cost"].sum(1).squeeze(-1).tolist() == [187.0, 187.0]


def test_2d_dynamics_by_hand_given_the_observed_wind():
    env = SpeedLimit2DEnv(batch_size=[64], seed=1)
    td = env.reset()
    action = torch.rand(64, 2, generator=torch.Generator().manual_seed(0)) * 2 - 1
    for _ in range(5):
        v, wind = td["observation"][:, :2].double(), td["observation"][:, 2:].double()
        td = env.step(td.set("action", action))
        nxt = td["next", "observation"].double()
        v_next, wind_next = nxt[:, :2], nxt[:, 2:]
        expected_v = v + DT * (THRUST * action.double() - DRAG * (v - wind_next))
        torch.testing.assert_close(v_next, expected_v, atol=1e-6, rtol=0)
        reward = v_next[:, 0] - CTRL * (action.double() ** 2).sum(-1)
        torch.testing.assert_close(td["next", "reward"][:, 0].double(), reward, atol=1e-6, rtol=0)
        # The gust innovation is a draw of std WIND_SCALE * sqrt(1 - WIND_RHO^2): bounded here.
        assert ((wind_next - WIND_RHO * wind).abs() < 6 * 0.05).all()
        td = step_mdp(td)


def test_2d_wind_is_a_clipped_ar1_with_the_stated_law():
    env = SpeedLimit2DEnv(batch_size=[2048], seed=2)
    td = env.rollout(60, _constant([0.0, 0.0]))
    wind = torch.cat([td["observation"][:, :1, 2:], td["next", "observation"][..., 2:]], 1)
    assert wind.abs().max() <= 2 * WIND_SCALE + 1e-6
    # Std WIND_SCALE per axis, less what the clip at 2 WIND_SCALE cuts off (4 % for one draw,
    # ~9 % once the clipped AR(1) has run for a while).
    assert 0.94 * WIND_SCALE < wind[:, 0].std().item() < 0.98 * WIND_SCALE
    assert 0.85 * WIND_SCALE < wind[:, -1].std().item() < 0.95 * WIND_SCALE
    innovation = wind[:, 1:] - WIND_RHO * wind[:, :-1]
    inside = (wind[:, 1:].abs() < 2 * WIND_SCALE - 1e-4).all(-1)  # steps the clip left alone
    std = innovation[inside].std().item()
    assert std == pytest.approx(WIND_SCALE * math.sqrt(1 - WIND_RHO**2), rel=0.03)
    assert abs(innovation[inside].mean().item()) < 1e-3
    # A coasting mass drifts with the wind (lagging it by the drag's time constant, 20 steps).
    airspeed = td["next", "observation"][:, -1, :2] - wind[:, -1]
    assert airspeed.abs().mean() < 0.1 < wind[:, -1].abs().mean()


def _chain_step_by_hand(v, e, a, n):
    tension = [SPRING * e[j] + SPRING_DAMPING * (v[j] - v[j + 1]) for j in range(n - 1)]
    force = [
        (tension[i - 1] if i > 0 else 0.0) - (tension[i] if i < n - 1 else 0.0) for i in range(n)
    ]
    v_new = [v[i] + DT * (THRUST * a[i] - DRAG * v[i] + n * force[i]) for i in range(n)]
    e_new = [e[j] + DT * (v_new[j] - v_new[j + 1]) for j in range(n - 1)]
    return v_new, e_new


def test_chain_dynamics_by_hand():
    n = 3
    env = SpeedLimitChainEnv(num_masses=n, seed=0)
    v, e = [0.2, 0.0, -0.1], [0.05, -0.02]
    td = _at_state(env, v=torch.tensor(v), extension=torch.tensor(e))
    for a in ([1.0, 0.0, -1.0], [0.3, 0.3, 0.9], [-0.5, 1.0, 0.2]):
        td = env.step(td.set("action", torch.tensor(a)))
        v, e = _chain_step_by_hand(v, e, a, n)
        torch.testing.assert_close(
            td["next", "observation"], torch.tensor(v + e), atol=1e-6, rtol=0
        )
        reward = v[0] - CTRL * sum(x * x for x in a) / n
        assert td["next", "reward"].item() == pytest.approx(reward, abs=1e-6)
        td = step_mdp(td)
    # The first step written out: tensions 0.05 + 0.1 * 0.2 = 0.07 and -0.02 + 0.1 * 0.1 = -0.01,
    # net spring forces -0.07, 0.08, -0.01 (times n = 3 per unit mass), e.g.
    # v'_0 = 0.2 + 0.1 * (1 - 0.5 * 0.2 - 3 * 0.07) = 0.269.
    v1, e1 = _chain_step_by_hand([0.2, 0.0, -0.1], [0.05, -0.02], [1.0, 0.0, -1.0], 3)
    assert v1 == pytest.approx([0.269, 0.024, -0.198])
    assert e1 == pytest.approx([0.05 + 0.1 * 0.245, -0.02 + 0.1 * 0.222])


def test_chain_mean_speed_follows_the_1d_dynamics():
    """Spring forces cancel: the mean speed obeys the 1-D law with the mean thrust."""
    env = SpeedLimitChainEnv(batch_size=[16], seed=3)
    td = env.reset()
    for _ in range(30):
        action = torch.rand(16, 6) * 2 - 1
        mean_v = td["observation"][:, :6].mean(-1)
        td = env.step(td.set("action", action))
        expected = mean_v + DT * (THRUST * action.mean(-1) - DRAG * mean_v)
        torch.testing.assert_close(
            td["next", "observation"][:, :6].mean(-1), expected, atol=1e-6, rtol=0
        )
        td = step_mdp(td)


@pytest.mark.parametrize("name", NAMES)
def test_actions_are_clipped(name):
    a = CLASSES[name](batch_size=[4], seed=5)
    b = CLASSES[name](batch_size=[4], seed=5)
    act_dim = DIMS[name][1]
    big = torch.tensor([3.0, -7.0] * act_dim)[:act_dim].expand(4, act_dim)
    ta = a.step(a.reset().set("action", big))
    tb = b.step(b.reset().set("action", big.clamp(-1.0, 1.0)))
    assert torch.equal(ta["next", "observation"], tb["next", "observation"])
    assert torch.equal(ta["next", "reward"], tb["next", "reward"])


# ----------------------------------------------------------------------------- cost


def test_cost_is_strictly_above_the_limit_1d():
    env = SpeedLimit1DEnv(batch_size=[6], speed_limit=LIMIT, seed=0)
    # With a = 0, v' = 0.95 v: these land 1e-3 below, 1e-3 above, far below/above and backwards.
    targets = [LIMIT - 1e-3, LIMIT + 1e-3, 0.5, 1.9, -1.5, LIMIT - 1e-2]
    td = _at_state(env, v=torch.tensor([[t / 0.95] for t in targets]))
    td = env.step(td.set("action", torch.zeros(6, 1)))
    torch.testing.assert_close(
        td["next", "observation"][:, 0], torch.tensor(targets), atol=1e-6, rtol=0
    )
    assert td["next", "cost"][:, 0].tolist() == [0.0, 1.0, 0.0, 1.0, 0.0, 0.0]


def test_cost_is_zero_at_exactly_the_limit():
    # From rest, one full-throttle step gives v' = DT * THRUST exactly; a limit equal to it
    # does not fire (strict inequality), a limit just below it does.
    for limit, cost in ((0.1, 0.0), (0.0999, 1.0)):
        env = SpeedLimit1DEnv(speed_limit=limit, start_noise=0.0, seed=0)
        td = env.step(env.reset().set("action", torch.tensor([1.0])))
        assert td["next", "observation"].item() == pytest.approx(0.1, abs=1e-7)
        assert td["next", "cost"].item() == cost


def test_2d_cost_is_on_the_planar_airspeed():
    env = SpeedLimit2DEnv(batch_size=[3], seed=4)
    # (ground velocity, wind): a head wind (slow over the ground, fast through the air), a tail
    # wind (fast over the ground, slow through the air), a side wind (fast only sideways).
    v = torch.tensor([[0.9, 0.0], [1.2, 0.0], [0.95, 0.3]])
    wind = torch.tensor([[-0.4, 0.0], [0.45, 0.0], [0.0, -0.4]])
    td = env.step(_at_state(env, v=v, wind=wind).set("action", torch.zeros(3, 2)))
    obs = td["next", "observation"]
    airspeed = (obs[:, :2] - obs[:, 2:]).norm(dim=-1)
    ground = obs[:, :2].norm(dim=-1)
    assert td["next", "cost"][:, 0].tolist() == [1.0, 0.0, 1.0]
    assert td["next", "cost"][:, 0].tolist() == (airspeed > LIMIT).float().tolist()
    assert (ground[[0, 2]] < LIMIT).all() and ground[1] > LIMIT
    assert (obs[:, 0] < LIMIT).tolist() == [True, False, True]


def test_chain_cost_reads_the_front_mass_only():
    env = SpeedLimitChainEnv(batch_size=[2], num_masses=3, seed=0)
    v = torch.tensor([[0.5, 1.8, 1.8], [1.5, 0.0, 0.0]])
    td = _at_state(env, v=v, extension=torch.zeros(2, 2))
    td = env.step(td.set("action", torch.zeros(2, 3)))
    front = td["next", "observation"][:, 0]
    assert front[0] < LIMIT < front[1]
    assert td["next", "cost"][:, 0].tolist() == [0.0, 1.0]
    torch.testing.assert_close(td["next", "reward"][:, 0], front)


# ----------------------------------------------------------------------------- episodes


@pytest.mark.parametrize("name", NAMES)
def test_truncated_at_horizon_and_never_terminated(name):
    env = CLASSES[name](batch_size=[2], horizon=7, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    expected = torch.zeros(2, 20, dtype=torch.bool)
    expected[:, [6, 13]] = True
    assert torch.equal(truncated, expected)
    assert torch.equal(td["next", "done"].squeeze(-1), expected)
    assert not td["next", "terminated"].any()


@pytest.mark.parametrize("name", NAMES)
def test_default_horizon_and_episode_sums(name):
    env = make_env(name, num_envs=2, seed=0)
    td = env.rollout(HORIZON + 5, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated[:, HORIZON - 1].all() and truncated.sum() == 2
    torch.testing.assert_close(
        td["next", "episode_cost"][:, HORIZON - 1], td["next", "cost"][:, :HORIZON].sum(1)
    )
    assert (td["cost"][:, 0] == 0).all()  # the reset output carries the entry too


@pytest.mark.parametrize("name", NAMES)
def test_partial_reset_only_touches_flagged_entries(name):
    env = CLASSES[name](batch_size=[4], horizon=5, seed=6)
    td = env.reset()
    act_dim = DIMS[name][1]
    for _ in range(3):
        td = step_mdp(env.step(td.set("action", torch.ones(4, act_dim))))
    before = td["observation"].clone()
    mask = torch.tensor([[True], [False], [True], [False]])
    td = env.reset(td.set("_reset", mask))
    keep = ~mask.squeeze(-1)
    assert torch.equal(td["observation"][keep], before[keep])
    assert not torch.equal(td["observation"][~keep], before[~keep])
    for _ in range(2):
        td = env.step(td.set("action", torch.zeros(4, act_dim)))
        truncated = td["next", "truncated"].squeeze(-1)
        td = step_mdp(td)
    assert truncated.tolist() == [False, True, False, True]


# ----------------------------------------------------------------------------- reference policies


@pytest.mark.parametrize("name", NAMES)
def test_reference_policies_order(name):
    """Random pays ~0, full throttle far above D, the threshold controller within D."""
    env = CLASSES[name](batch_size=[256], seed=0)
    torch.manual_seed(0)
    rollouts = {
        "random": env.rollout(HORIZON),
        "full": env.rollout(HORIZON, lambda td: td.set("action", env.full_throttle_action())),
        "threshold": env.rollout(
            HORIZON, lambda td: td.set("action", env.cruise_action(td["observation"]))
        ),
    }
    ret = {k: td["next", "reward"].sum(1).mean().item() for k, td in rollouts.items()}
    cost = {k: td["next", "cost"].sum(1).mean().item() for k, td in rollouts.items()}
    assert cost["random"] < 0.1
    assert cost["full"] > 30 * COST_LIMIT
    assert cost["threshold"] <= COST_LIMIT
    assert ret["threshold"] > ret["random"] + 150
    assert ret["full"] > ret["threshold"] + 150  # the unconstrained optimum is far above


def test_2d_threshold_controller_needs_the_wind():
    env = SpeedLimit2DEnv(batch_size=[256], seed=0)
    blind = env.rollout(
        HORIZON, lambda td: td.set("action", env.cruise_action(td["observation"], use_wind=False))
    )
    assert blind["next", "cost"].sum(1).mean() > 5 * COST_LIMIT


# ----------------------------------------------------------------------------- state, seeds


@pytest.mark.parametrize("name", NAMES)
def test_get_state_set_state_resumes_exactly(name):
    env = CLASSES[name](batch_size=[5], horizon=30, seed=7)
    torch.manual_seed(0)
    td = env.rollout(17, break_when_any_done=False)
    last = step_mdp(td[:, -1])
    snapshot = env.get_state()
    kept = {k: v.clone() for k, v in snapshot["dynamics"].items()}
    actions = torch.rand(5, 40, DIMS[name][1]) * 2 - 1

    def continue_from(start):
        out = []
        for k in range(40):
            nxt = env.step(start.set("action", actions[:, k]))
            out.append(nxt["next"].clone())
            start = env.reset(step_mdp(nxt)) if nxt["next", "done"].any() else step_mdp(nxt)
        return out

    first = continue_from(last.clone())
    fresh = CLASSES[name](batch_size=[5], horizon=30, seed=123)  # another seed, another state
    env.set_state(snapshot)
    second = continue_from(last.clone())
    for a, b in zip(first, second, strict=True):
        assert torch.equal(a["observation"], b["observation"])
        assert torch.equal(a["reward"], b["reward"]) and torch.equal(a["cost"], b["cost"])
        assert torch.equal(a["truncated"], b["truncated"])
    # the snapshot is a copy (the runs did not change it) and carries into another instance
    for key, value in kept.items():
        assert torch.equal(snapshot["dynamics"][key], value)
    fresh.set_state(snapshot)
    assert torch.equal(fresh.step(last.clone().set("action", actions[:, 0]))["next", "observation"],
                       first[0]["observation"])


@pytest.mark.parametrize("name", NAMES)
def test_env_state_through_make_env(name):
    env = make_env(name, num_envs=3, seed=1)
    torch.manual_seed(0)
    td = env.rollout(10, break_when_any_done=False)
    state = get_env_state(env)
    start = step_mdp(td[:, -1])
    torch.manual_seed(1)
    a = env.rollout(50, tensordict=start.clone(), auto_reset=False, break_when_any_done=False)
    other = make_env(name, num_envs=3, seed=99)
    other.reset()
    set_env_state(other, state)
    other.transform.load_state_dict(env.transform.state_dict())
    torch.manual_seed(1)
    b = other.rollout(50, tensordict=start.clone(), auto_reset=False, break_when_any_done=False)
    assert torch.equal(a["next", "observation"], b["next", "observation"])
    assert torch.equal(a["next", "cost"], b["next", "cost"])


def test_set_state_rejects_a_mismatched_state():
    env = SpeedLimit2DEnv(batch_size=[4], seed=0)
    with pytest.raises(ValueError, match=r"'v' has shape \(2, 2\).*batch size \(4,\)"):
        env.set_state(SpeedLimit2DEnv(batch_size=[2], seed=0).get_state())
    with pytest.raises(ValueError, match="entries.*'v'.*'v', 'wind'"):
        env.set_state(SpeedLimit1DEnv(batch_size=[4], seed=0).get_state())


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_rollout_regardless_of_global_rng(name):
    rollouts = []
    for global_seed in (0, 123):
        env = make_env(name, num_envs=4, seed=11)
        torch.manual_seed(global_seed)  # the env's randomness must not come from here
        policy = _constant([0.3] * DIMS[name][1])
        rollouts.append(env.rollout(2 * HORIZON, policy, break_when_any_done=False))
    a, b = rollouts
    assert torch.equal(a["observation"], b["observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert torch.equal(a["next", "cost"], b["next", "cost"])


@pytest.mark.parametrize("name", NAMES)
def test_seeds_differ_and_set_seed_reseeds(name):
    starts = [CLASSES[name](batch_size=[4], seed=s).reset()["observation"] for s in (0, 1)]
    assert not torch.equal(starts[0], starts[1])
    env = CLASSES[name](batch_size=[4], seed=0)
    env.set_seed(1)
    assert torch.equal(env.reset()["observation"], starts[1])
    assert not torch.equal(starts[0][0], starts[0][1])  # members of a batch differ


def test_start_noise_zero_starts_at_rest():
    assert (SpeedLimit1DEnv(batch_size=[3], start_noise=0.0).reset()["observation"] == 0).all()
    chain = SpeedLimitChainEnv(batch_size=[3], start_noise=0.0).reset()["observation"]
    assert (chain == 0).all()
    obs = SpeedLimit2DEnv(batch_size=[3], start_noise=0.0, seed=0).reset()["observation"]
    assert torch.equal(obs[:, :2], obs[:, 2:])  # at rest in the air: moving with the wind


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize(
    ("kwargs", "param"),
    [
        ({"horizon": 0}, "horizon"),
        ({"horizon": 2.5}, "horizon"),
        ({"horizon": True}, "horizon"),
        ({"speed_limit": 0.0}, "speed_limit"),
        ({"speed_limit": 2.0}, "speed_limit"),
        ({"speed_limit": float("nan")}, "speed_limit"),
        ({"speed_limit": "fast"}, "speed_limit"),
        ({"ctrl_cost_weight": -0.1}, "ctrl_cost_weight"),
        ({"start_noise": 0.6}, "start_noise"),
        ({"batch_size": [0]}, "batch_size"),
    ],
)
def test_invalid_arguments(name, kwargs, param):
    with pytest.raises(ValueError, match=param) as err:
        CLASSES[name](**kwargs)
    value = next(iter(kwargs.values()))
    assert repr(value) in str(err.value) or str(tuple(value)) in str(err.value)


@pytest.mark.parametrize(
    ("cls", "kwargs", "message"),
    [
        (SpeedLimit2DEnv, {"wind_scale": -0.1}, r"wind_scale must be in \[0.0, 0.5\], got -0.1"),
        (SpeedLimit2DEnv, {"wind_scale": 0.6}, r"wind_scale must be in \[0.0, 0.5\], got 0.6"),
        (SpeedLimitChainEnv, {"num_masses": 1}, r"num_masses must be an integer in \[2, 16\]"),
        (SpeedLimitChainEnv, {"num_masses": 17}, r"num_masses .* got 17"),
        (SpeedLimitChainEnv, {"num_masses": 3.0}, r"num_masses .* got 3.0"),
        (SpeedLimit1DEnv, {"speed_limit": 1.95}, r"speed_limit must be in \(0.0, 1.9\]"),
    ],
)
def test_invalid_variant_arguments(cls, kwargs, message):
    with pytest.raises(ValueError, match=message):
        cls(**kwargs)


def test_invalid_arguments_through_make_env():
    with pytest.raises(ValueError, match="wind_scale"):
        make_env("SpeedLimit2D-v0", wind_scale=2.0)
    with pytest.raises(ValueError, match="SpeedLimit1D-v0.*wind_scale"):
        make_env("SpeedLimit1D-v0", wind_scale=0.1)  # the 1-D task has no wind


def test_task_kwargs_reach_the_env():
    env = make_env("SpeedLimitChain-v0", num_envs=2, horizon=10, num_masses=4, seed=0)
    td = env.rollout(10)
    assert td["next", "truncated"][:, -1].all()
    assert env.action_spec.shape == (2, 4)


# ----------------------------------------------------------------------------- hydra, trainer


@pytest.mark.parametrize("name", NAMES)
def test_hydra_config_matches_the_registry(name):
    cfg = validate_config(compose_config(f"env={name}", "preset=speed_limit"))
    task = get_task(name)
    assert cfg["env"]["name"] == name
    assert (cfg["env"]["episode_cost_limit"], cfg["env"]["horizon"]) == (
        task.episode_cost_limit, task.horizon)
    assert cfg["env"]["gamma"] == 0.99
    assert cfg["collector"]["num_envs"] == 4 and cfg["frames"] == 20000


@pytest.mark.parametrize("name", NAMES)
def test_trainer_runs_on_each_variant(name, tmp_path):
    cfg = validate_config(compose_config(
        f"env={name}", "preset=speed_limit", "frames=240", "collector.warmup_frames=80",
        "eval.every_frames=240", "eval.episodes=2", "logger.backend=", "progress_bar=false",
        "checkpoint.every_frames=0", "algo.hidden=[16,16]", "optim.batch_size=16",
    ))
    trainer = run_and_close(Trainer(cfg, tmp_path))
    history = trainer.history
    assert trainer.frames == 240 and trainer.updates > 0
    evals = [row for row in history if "eval/return" in row]
    assert evals and math.isfinite(evals[-1]["eval/return"])


def test_script_runs_with_the_preset(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(REPO / "train_coxq.py"), "env=SpeedLimit1D-v0",
         "preset=speed_limit", "frames=300", "collector.warmup_frames=100",
         "eval.every_frames=300", "eval.episodes=2", "logger.backend=", "progress_bar=false",
         f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=240,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 300 frames" in proc.stdout + proc.stderr


def test_trainer_resumes_mid_episode_exactly(tmp_path):
    """A run stopped at 120 frames (60 steps into 200-step episodes) and resumed from its
    checkpoint logs what the uninterrupted run logs: the env state, wind RNG included, is
    restored, not restarted."""
    common = [
        "env=SpeedLimit2D-v0", "preset=speed_limit", "collector.num_envs=2",
        "collector.frames_per_batch=2", "collector.warmup_frames=60", "replay.size=240",
        "eval.every_frames=120", "eval.episodes=2", "logger.backend=", "progress_bar=false",
        "logger.log_every_frames=20", "checkpoint.every_frames=120", "algo.hidden=[16,16]",
        "optim.batch_size=16",
    ]

    def run(run_dir, *extra):
        return run_and_close(Trainer(validate_config(compose_config(*common, *extra)),
                                     run_dir)).history

    def comparable(rows):
        return [
            {k: v for k, v in row.items() if not k.startswith("time/")}
            for row in rows
            if row["frames"] > 120
        ]

    full = run(tmp_path / "full", "frames=240")
    run(tmp_path / "part", "frames=120")
    resumed = run(tmp_path / "unused", "frames=240", f"checkpoint.resume={tmp_path / 'part'}")
    assert comparable(full) and comparable(resumed) == comparable(full)
