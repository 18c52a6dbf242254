"""A step whose physics fails ends the episode as Safety-Gymnasium's exception branch does."""

from __future__ import annotations

import logging

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import coxq_torchrl.envs  # noqa: F401  (registers the coxq/ ids)
from coxq_torchrl.envs.navigation import SafeNavigationEnv, build_navigation


def _raise_fatal(*args, **kwargs):
    raise mujoco.FatalError("mj_stackAlloc: insufficient memory")


def _assert_failed_step(out, before):
    obs, reward, terminated, truncated, info = out
    assert reward == -10.0
    assert not terminated and truncated
    assert info == {"cost": 1.0, "goal_met": False, "cost_exception": 1.0}
    assert np.array_equal(obs, before)  # the last observation before the failed step


@pytest.mark.parametrize("task", ["Goal", "Button"])  # one mj_step call, or one per physics step
def test_a_mujoco_error_during_a_step_truncates_with_a_cost(monkeypatch, caplog, task):
    env = SafeNavigationEnv("Point", task, 1)
    before, _ = env.reset(seed=0)
    before, *_ = env.step(np.array([0.5, 0.2], np.float32))
    monkeypatch.setattr(mujoco, "mj_step", _raise_fatal)
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.envs.navigation.env"):
        out = env.step(np.array([0.5, 0.2], np.float32))
    _assert_failed_step(out, before)
    assert "mj_stackAlloc: insufficient memory" in caplog.text
    assert "truncated" in caplog.text
    # The world is broken: stepping on is refused until a reset.
    with pytest.raises(RuntimeError, match=r"physics failed.*call reset\(\) before stepping"):
        env.step(np.zeros(2, np.float32))
    monkeypatch.undo()
    env.reset(seed=1)
    _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert not terminated and not truncated and "cost_exception" not in info


def test_a_diverging_simulation_truncates_instead_of_resetting_the_world(caplog):
    # MuJoCo meets a huge velocity, warns and resets mjData: the robot and every object jump
    # to their model defaults. That step must end the episode, not carry on in that world.
    env = SafeNavigationEnv("Point", "Goal", 1)
    before, _ = env.reset(seed=0)
    env.data.qvel[:] = 1e11
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.envs.navigation.env"):
        out = env.step(np.zeros(2, np.float32))
    _assert_failed_step(out, before)
    assert "mjWARN_BADQVEL" in caplog.text
    env.reset(seed=0)
    *_, truncated, info = env.step(np.zeros(2, np.float32))
    assert not truncated and info["cost"] == 0.0


def test_the_failed_step_reaches_torchrl_as_a_truncation_with_cost(monkeypatch):
    env = build_navigation("SafetyPointGoal1-v0")
    td = env.reset()
    monkeypatch.setattr(mujoco, "mj_step", _raise_fatal)
    td = env.rand_step(td)
    assert td["next", "cost"].item() == 1.0
    assert td["next", "reward"].item() == -10.0
    assert td["next", "truncated"].item() and not td["next", "terminated"].item()


def test_gym_make_passes_the_truncation_through_its_wrappers(monkeypatch):
    env = gym.make("coxq/SafetyCarPush1-v0")
    env.reset(seed=0)
    monkeypatch.setattr(mujoco, "mj_step", _raise_fatal)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert (reward, terminated, truncated, info["cost"]) == (-10.0, False, True, 1.0)
