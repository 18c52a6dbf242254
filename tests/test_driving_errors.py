"""The driving tasks without SMARTS: registration, clear errors, the action mapping."""

import importlib.util
import math

import numpy as np
import pytest

from coxq_torchrl.envs import available_envs, get_task, make_env
from coxq_torchrl.envs.driving import EPISODE_COST_LIMIT, HORIZON
from coxq_torchrl.envs.driving.env import OBS_DIM, action_to_relative_pose
from coxq_torchrl.envs.driving.scenarios import scenario_dir, traffic_params
from coxq_torchrl.envs.driving.scripted import route_following_action


def test_tasks_registered_whether_or_not_smarts_is_installed():
    assert available_envs("driving") == [
        "SmartsIntersection-v0",
        "SmartsOvertaking-v0",
        "SmartsTJunction-v0",
    ]
    task = get_task("SmartsTJunction-v0")
    assert (task.horizon, task.episode_cost_limit) == (HORIZON, EPISODE_COST_LIMIT) == (250, 1.0)


def test_missing_extra_names_it(monkeypatch):
    real = importlib.util.find_spec

    def hide_smarts(name, *args, **kwargs):
        return None if name.split(".")[0] == "smarts" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", hide_smarts)
    with pytest.raises(ImportError, match=r"pip install 'coxq-torchrl\[driving\]'"):
        make_env("SmartsOvertaking-v0")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"traffic_rate": -1.0}, r"traffic_rate must be a number in \[0.0, 3600.0\], got -1.0"),
        ({"traffic_rate": "busy"}, "traffic_rate must be a number"),
        ({"leader_speed": 2.0}, r"unknown traffic parameter\(s\) \['leader_speed'\]"),
    ],
)
def test_traffic_params_validated(kwargs, match):
    with pytest.raises(ValueError, match=match):
        traffic_params("tjunction", **kwargs)


def test_unknown_scenario():
    with pytest.raises(ValueError, match="scenario must be one of"):
        traffic_params("roundabout")


def test_cache_folder_depends_on_traffic(tmp_path):
    a = scenario_dir("overtaking", traffic_params("overtaking"), tmp_path)
    b = scenario_dir("overtaking", traffic_params("overtaking", leader_speed=5.0), tmp_path)
    assert a != b and a.parent == b.parent == tmp_path
    assert a == scenario_dir("overtaking", traffic_params("overtaking"), tmp_path)


def test_action_mapping_is_in_the_heading_frame():
    # SMARTS heading 0 faces north; -pi/2 faces east.
    dx, dy, dh = action_to_relative_pose([1.0, 0.0], heading=-math.pi / 2)
    assert dx == pytest.approx(2.0) and dy == pytest.approx(0.0, abs=1e-12) and dh == 0.0
    dx, dy, dh = action_to_relative_pose([0.0, 1.0], heading=0.0)  # half speed, full left
    assert dh == pytest.approx(0.2)
    assert math.hypot(dx, dy) == pytest.approx(1.0) and dx < 0  # left of north is west
    assert np.allclose(
        action_to_relative_pose([5.0, -5.0], 0.0), action_to_relative_pose([1, -1], 0)
    )


def test_route_follower_stops_behind_a_car():
    obs = np.zeros(OBS_DIM, dtype=np.float32)
    obs[10:12] = [0.4, 0.0]  # route straight ahead
    assert route_following_action(obs)[0] > -1.0  # drives
    obs[23:28] = [8.0 / 50, 0.0, 0.0, 0.0, 1.0]  # a car 8 m ahead in the lane
    assert route_following_action(obs)[0] == -1.0  # stands still


@pytest.mark.parametrize(
    "name", ["SmartsOvertaking-v0", "SmartsIntersection-v0", "SmartsTJunction-v0"]
)
def test_driving_configs_compose_and_validate(name):
    from toy_run import compose_config

    from coxq_torchrl.configs.validation import validate_config
    from coxq_torchrl.trainers.builders import q_cost_limit

    cfg = validate_config(compose_config(f"env={name}", "preset=driving",
                                         "+env.kwargs.traffic_rate=0.0"))
    assert (cfg["env"]["horizon"], cfg["env"]["episode_cost_limit"], cfg["env"]["gamma"]) == (
        250,
        1.0,
        0.99,
    )
    assert cfg["env"]["kwargs"] == {"traffic_rate": 0.0}
    # preset=driving sets the authors' Q-scale limit; without it, (D / T) / (1 - gamma) = 0.4
    assert q_cost_limit(cfg) == pytest.approx(2.5)
    exploration = cfg["algo"]["exploration"]
    assert exploration["mode"] == "cox" and not exploration["budget"]["enabled"]  # fixed delta
    assert (exploration["mgda"], exploration["rising_step"]) == ("always", "zero")


def test_evaluation_arguments_validated():
    from coxq_torchrl.evaluation.evaluate_driving import evaluate_driving

    with pytest.raises(ValueError, match="env must be one of"):
        evaluate_driving("ToyHazard-v0")
    with pytest.raises(ValueError, match="episodes must be an integer >= 1, got 0"):
        evaluate_driving("SmartsTJunction-v0", episodes=0)
    with pytest.raises(ValueError, match="policy must be 'route' or 'stationary'"):
        evaluate_driving("SmartsTJunction-v0", policy="fast")
