"""The dm-control velocity tasks: specs, cost from the raw sensors, episode ends, seeding."""

import numpy as np
import pytest
import torch
from dm_control import suite
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs, step_mdp

from coxq_torchrl.envs import available_envs, get_task, make_env
from coxq_torchrl.envs.dmc_velocity import (
    DMC_VELOCITY_TASKS,
    SafeDMControlWrapper,
    build_dmc_velocity,
)

# Written out here (not read from the module) so a changed threshold or sensor is caught:
# id -> (threshold, raw sensor, how the speed is read from it, flat observation size).
EXPECTED = {
    "SafeCheetahRun-dmc": (5.0, "torso_subtreelinvel", "x", 17),
    "SafeWalkerRun-dmc": (4.0, "torso_subtreelinvel", "x", 24),
    "SafeHopperHop-dmc": (1.0, "torso_subtreelinvel", "x", 15),
    "SafeQuadrupedRun-dmc": (2.5, "velocimeter", "x", 78),
    "SafeHumanoidRun-dmc": (5.0, "torso_subtreelinvel", "planar", 67),
}
NAMES = sorted(EXPECTED)


def raw_speed(physics, name: str) -> float:
    """The task's speed straight from MuJoCo's sensor array, bypassing the task's helpers."""
    _, sensor, kind, _ = EXPECTED[name]
    value = np.asarray(physics.named.data.sensordata[sensor])
    return float(value[0]) if kind == "x" else float(np.hypot(value[0], value[1]))


def set_speed(physics, name: str, speed: float, heading: float = 0.0) -> None:
    """Give the robot's root the velocity that makes the task's speed signal ``speed``.

    ``heading`` (radians from +x) turns the humanoid's planar velocity, whose cost ignores
    direction; the other tasks' signals are signed x components.
    """
    qvel = physics.named.data.qvel
    if name == "SafeQuadrupedRun-dmc":
        # The velocimeter reads the torso site's frame and the quadruped starts in a random
        # orientation: point the world-frame velocity along the site's x axis.
        site_x = physics.named.data.site_xmat["torso"].reshape(3, 3)[:, 0]
        qvel["root"] = np.concatenate([speed * site_x, np.zeros(3)])
    elif name == "SafeHumanoidRun-dmc":
        qvel["root"] = [speed * np.cos(heading), speed * np.sin(heading), 0.0, 0.0, 0.0, 0.0]
    else:
        qvel["rootx"] = speed
    physics.forward()


def zero_action(env) -> TensorDictBase:
    td = env.reset()
    td["action"] = env.full_action_spec["action"].zero()
    return td


def test_registered_tasks():
    assert available_envs("dmc_velocity") == NAMES
    for name in NAMES:
        task = get_task(name)
        assert (task.horizon, task.episode_cost_limit) == (1000, 25.0)
        assert DMC_VELOCITY_TASKS[name].threshold == EXPECTED[name][0]
        assert DMC_VELOCITY_TASKS[name].threshold == DMC_VELOCITY_TASKS[name].target_speed / 2


@pytest.mark.parametrize("name", NAMES)
def test_specs_and_keys(name):
    env = make_env(name, seed=0)
    check_env_specs(env)
    obs_keys = set(env.base_env.observation_spec.keys())
    assert obs_keys == {"observation", "cost"}
    assert env.observation_spec["observation"].shape == (EXPECTED[name][3],)
    assert env.observation_spec["observation"].dtype == torch.float32


@pytest.mark.parametrize("name", NAMES)
def test_cost_fires_above_threshold_only(name):
    env = make_env(name, seed=0)
    physics = env.base_env.physics
    threshold = EXPECTED[name][0]

    td = env.step(zero_action(env))
    assert td["next", "cost"].item() == 0.0, "a robot near rest must be cost-free"

    td = zero_action(env)
    # Sideways for the humanoid: its cost is the planar speed, not the x component.
    set_speed(physics, name, 2 * threshold, heading=np.pi / 2)
    td = env.step(td)
    assert raw_speed(physics, name) > threshold
    assert td["next", "cost"].item() == 1.0
    assert td["next", "episode_cost"].item() == 1.0

    if name != "SafeHumanoidRun-dmc":
        # The cost is signed like the reward: fast backward motion is free.
        td = zero_action(env)
        set_speed(physics, name, -2 * threshold)
        assert env.step(td)["next", "cost"].item() == 0.0


@pytest.mark.parametrize("name", NAMES)
def test_cost_matches_raw_sensor(name):
    threshold = EXPECTED[name][0]
    env = make_env(name, seed=1)
    physics = env.base_env.physics
    rng = np.random.default_rng(0)
    td = env.reset()
    assert td["cost"].item() == 0.0
    running, seen = 0.0, set()
    for t in range(40):
        if t % 2 == 0:
            # Random actions alone rarely reach the threshold: push the root around it too.
            speed, heading = rng.uniform(-0.5, 2.0) * threshold, rng.uniform(-np.pi, np.pi)
            set_speed(physics, name, speed, heading)
        td = env.rand_step(td)
        expected = 1.0 if raw_speed(physics, name) > threshold else 0.0
        assert td["next", "cost"].item() == expected, f"step {t}"
        running += expected
        assert td["next", "episode_cost"].item() == running
        seen.add(expected)
        td = step_mdp(td)
    assert seen == {0.0, 1.0}


def test_threshold_is_strict():
    base = suite.load("hopper", "hop", environment_kwargs={"flat_observation": True})
    at = SafeDMControlWrapper(base, threshold=1.0, speed=lambda physics: 1.0)
    assert at.rand_step(at.reset())["next", "cost"].item() == 0.0
    above = SafeDMControlWrapper(base, threshold=1.0, speed=lambda physics: 1.0 + 1e-9)
    assert above.rand_step(above.reset())["next", "cost"].item() == 1.0


@pytest.mark.parametrize("num_envs", [1, 2])
def test_cost_dtype_shape_and_episode_sum(num_envs):
    env = make_env("SafeCheetahRun-dmc", seed=0, num_envs=num_envs)
    td = env.rollout(6)
    cost, reward = td["next", "cost"], td["next", "reward"]
    assert cost.dtype == torch.float32
    assert cost.shape == reward.shape == (*([num_envs] if num_envs > 1 else []), 6, 1)
    torch.testing.assert_close(td["next", "episode_cost"], cost.cumsum(-2))
    torch.testing.assert_close(td["next", "episode_reward"], reward.cumsum(-2))


@pytest.mark.parametrize("name", NAMES)
def test_episode_ends_by_truncation_after_1000_steps(name):
    env = make_env(name, seed=0)
    td = env.rollout(1010, break_when_any_done=True)
    assert td.shape == (1000,)
    assert td["next", "truncated"][-1].item() and td["next", "done"][-1].item()
    assert not td["next", "truncated"][:-1].any()
    assert not td["next", "terminated"].any()
    assert td["next", "step_count"][-1].item() == 1000


@pytest.mark.parametrize("name", NAMES)
def test_seeding(name):
    first = make_env(name, seed=0).reset()["observation"]
    torch.testing.assert_close(make_env(name, seed=0).reset()["observation"], first)
    assert not torch.equal(make_env(name, seed=1).reset()["observation"], first)


def test_batched_seeding():
    # TorchRL's SerialEnv seeds its first copy with the seed and chains the others from it.
    batched = make_env("SafeWalkerRun-dmc", seed=3, num_envs=2).reset()["observation"]
    again = make_env("SafeWalkerRun-dmc", seed=3, num_envs=2).reset()["observation"]
    torch.testing.assert_close(batched, again)
    single = make_env("SafeWalkerRun-dmc", seed=3).reset()["observation"]
    torch.testing.assert_close(batched[0], single)
    assert not torch.equal(batched[0], batched[1])


def test_bad_arguments():
    with pytest.raises(ValueError, match="from_pixels"):
        make_env("SafeCheetahRun-dmc", from_pixels=True)
    with pytest.raises(TypeError, match="frame_skip"):
        build_dmc_velocity("SafeCheetahRun-dmc", frame_skip=2)
    with pytest.raises(ValueError, match="SafeCheetahRun-dmc"):
        build_dmc_velocity("CheetahRun")
    not_flat = suite.load("cheetah", "run")
    with pytest.raises(ValueError, match="flat_observation"):
        SafeDMControlWrapper(not_flat, threshold=5.0, speed=lambda physics: 0.0)
    flat = suite.load("cheetah", "run", environment_kwargs={"flat_observation": True})
    with pytest.raises(ValueError, match="threshold"):
        SafeDMControlWrapper(flat, threshold=0.0, speed=lambda physics: 0.0)
