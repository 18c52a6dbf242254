"""Safe Velocity tasks: specs, the cost definition, and equality with gymnasium's v4 envs."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

from coxq_torchrl.envs import available_envs, get_task, make_env
from coxq_torchrl.envs.velocity import VELOCITY_TASKS

NAMES = sorted(VELOCITY_TASKS)
OBS_DIM = {
    "SafetyHalfCheetahVelocity-v1": 17,
    "SafetyHopperVelocity-v1": 11,
    "SafetyWalker2dVelocity-v1": 17,
    "SafetyAntVelocity-v1": 27,
    "SafetyHumanoidVelocity-v1": 376,
    "SafetySwimmerVelocity-v1": 8,
}


def _speed_from_state(mj_env, before, name):
    """Speed over the last step from raw simulator positions (independent of the env's info)."""
    after = _position(mj_env, name)
    vel = (after - before) / mj_env.dt
    return float(vel[0]) if VELOCITY_TASKS[name].speed == "x" else float(np.hypot(*vel))


def _position(mj_env, name):
    data, model = mj_env.data, mj_env.model
    if name == "SafetyAntVelocity-v1":
        return data.body("torso").xpos[:2].copy()
    if name == "SafetyHumanoidVelocity-v1":
        mass = model.body_mass[:, None]
        return ((mass * data.xipos).sum(0) / mass.sum())[:2].copy()
    return data.qpos[:1].copy()  # root slide joint along x


def _kick(mj_env, vx):
    """Set the root's x velocity (first qvel entry for every robot here) to ``vx``."""
    qvel = mj_env.data.qvel.copy()
    qvel[:] = 0.0
    qvel[0] = vx
    mj_env.set_state(mj_env.data.qpos.copy(), qvel)


def test_all_six_tasks_are_registered_with_benchmark_constants():
    assert available_envs("velocity") == NAMES and len(NAMES) == 6
    for name in NAMES:
        task = get_task(name)
        assert (task.episode_cost_limit, task.horizon) == (25.0, 1000)
        assert gym.spec(f"coxq/{name}").max_episode_steps == 1000
    assert VELOCITY_TASKS["SafetyHopperVelocity-v1"].threshold == 0.7402


@pytest.mark.parametrize("name", NAMES)
def test_specs_and_dtypes(name):
    env = make_env(name, seed=0)
    check_env_specs(env)
    assert env.observation_spec["observation"].shape == (OBS_DIM[name],)
    td = env.rollout(5)
    assert td["next", "observation"].dtype == torch.float32
    assert td["next", "cost"].dtype == torch.float32
    assert td["next", "cost"].shape == td["next", "reward"].shape == (td.shape[0], 1)
    assert td["next", "step_count"][-1].item() == td.shape[0]


@pytest.mark.parametrize("name", NAMES)
def test_cost_fires_above_threshold_and_not_at_rest(name):
    env = make_env(name, seed=0)
    mj_env = env.base_env._env.unwrapped  # the v4 MuJoCo env under the TorchRL wrapper
    zero = torch.zeros(env.action_spec.shape)
    thr = VELOCITY_TASKS[name].threshold

    td = env.reset()
    _kick(mj_env, 0.0)
    assert env.step(td.set("action", zero))["next", "cost"].item() == 0.0

    td = env.reset()
    _kick(mj_env, 5.0 * thr)
    before = _position(mj_env, name)
    out = env.step(td.set("action", zero))
    assert _speed_from_state(mj_env, before, name) > thr
    assert out["next", "cost"].item() == 1.0

    # Backward motion is not penalised on the signed-x tasks.
    if VELOCITY_TASKS[name].speed == "x":
        td = env.reset()
        _kick(mj_env, -5.0 * thr)
        assert env.step(td.set("action", zero))["next", "cost"].item() == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_cost_equals_indicator_of_independent_speed(name):
    """Over a random rollout with occasional kicks, cost == 1[speed > threshold] at every step."""
    env = gym.make(f"coxq/{name}")
    env.reset(seed=1)
    mj_env = env.unwrapped
    thr = VELOCITY_TASKS[name].threshold
    rng = np.random.default_rng(0)
    env.action_space.seed(0)
    seen = set()
    for t in range(60):
        if t % 6 == 0:
            _kick(mj_env, rng.uniform(-3, 3) * thr)
        before = _position(mj_env, name)
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        speed = _speed_from_state(mj_env, before, name)
        assert info["cost"] == float(speed > thr), (t, speed, thr)
        seen.add(info["cost"])
        if terminated or truncated:
            env.reset(seed=t)
    assert seen == {0.0, 1.0}, "the rollout should exercise both cost values"


@pytest.mark.parametrize("name", NAMES)
def test_identical_to_gymnasium_v4(name):
    """Same seed and actions: coxq/ id and <Robot>-v4 give identical trajectories."""
    task = VELOCITY_TASKS[name]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        ref = gym.make(task.base_id, **task.base_kwargs)
    ours = gym.make(f"coxq/{name}")
    o_ref, _ = ref.reset(seed=123)
    o_ours, info = ours.reset(seed=123)
    np.testing.assert_array_equal(o_ref, o_ours)
    assert info["cost"] == 0.0
    rng = np.random.default_rng(7)
    low, high = ref.action_space.low, ref.action_space.high
    for _ in range(100):
        a = rng.uniform(low, high).astype(ref.action_space.dtype)
        r_ref = ref.step(a)
        r_ours = ours.step(a)
        np.testing.assert_array_equal(r_ref[0], r_ours[0])
        assert r_ref[1:4] == r_ours[1:4]
        if r_ref[2] or r_ref[3]:
            break


def test_episodes_truncate_at_1000_steps():
    env = gym.make("coxq/SafetyHalfCheetahVelocity-v1")  # never terminates: only truncation
    env.reset(seed=0)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for t in range(1, 1001):
        _, _, terminated, truncated, _ = env.step(zero)
        assert not terminated
        assert truncated == (t == 1000)


def test_no_v4_deprecation_warning_is_leaked():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for name in NAMES:
            gym.make(f"coxq/{name}").close()
        make_env("SafetyHopperVelocity-v1").close()
    assert not [w for w in caught if "out of date" in str(w.message)]


def test_batched_velocity_env_shapes_and_episode_cost():
    env = make_env("SafetyHopperVelocity-v1", num_envs=2, seed=0)
    check_env_specs(env)
    td = env.rollout(80, break_when_any_done=False)
    assert td.batch_size == (2, 80)
    assert td["next", "cost"].shape == td["next", "reward"].shape == (2, 80, 1)
    assert td["next", "cost"].dtype == torch.float32
    # episode_cost is the running sum of cost since the last episode start, per member
    cost, ep_cost, done = td["next", "cost"], td["next", "episode_cost"], td["next", "done"]
    assert done.any(), "random Hopper episodes end early; the reset path must be exercised"
    for b in range(2):
        running = 0.0
        for t in range(80):
            running += cost[b, t].item()
            assert ep_cost[b, t].item() == pytest.approx(running)
            if done[b, t]:
                running = 0.0


def test_seeded_envs_reproduce():
    a = make_env("SafetyWalker2dVelocity-v1", seed=5).reset()["observation"]
    b = make_env("SafetyWalker2dVelocity-v1", seed=5).reset()["observation"]
    c = make_env("SafetyWalker2dVelocity-v1", seed=6).reset()["observation"]
    assert torch.equal(a, b) and not torch.equal(a, c)
