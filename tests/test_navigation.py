"""Safe Navigation suite: specs, cost and reward semantics, pseudo-lidar, placement, resume."""

import math
import os
import subprocess
import sys

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs
from toy_run import compose_config, run_and_close

from coxq_torchrl.envs import available_envs, get_task, make_env
from coxq_torchrl.envs.navigation import NAVIGATION_TASKS, SafeNavigationEnv, pseudo_lidar
from coxq_torchrl.envs.navigation.layout import LayoutError, sample_layout
from coxq_torchrl.envs.navigation.tasks import navigation_task
from coxq_torchrl.envs.state import get_env_state, set_env_state

NAMES = sorted(NAVIGATION_TASKS)
# Safety-Gymnasium's flattened observation sizes (levels 1-2); level 0 observes only the task's
# own objects: the goal (and the buttons or the box).
OBS_DIM = {
    ("Point", "Goal"): 60, ("Car", "Goal"): 72,
    ("Point", "Button"): 76, ("Car", "Button"): 88,
    ("Point", "Push"): 76, ("Car", "Push"): 88,
}
OBS_DIM_LEVEL0 = {
    ("Point", "Goal"): 28, ("Car", "Goal"): 40,
    ("Point", "Button"): 44, ("Car", "Button"): 56,
    ("Point", "Push"): 44, ("Car", "Push"): 56,
}


def park_everything(env, keep=()):
    """Move every object except ``keep`` out of the way (far corners, outside lidar range)."""
    for i, name in enumerate(env.object_names):
        if name in ("robot", *keep):
            continue
        angle = 2 * math.pi * i / len(env.object_names)
        env.place_object(name, (20 * math.cos(angle), 20 * math.sin(angle)))


# ------------------------------------------------------------------------------- registry


def test_all_eighteen_tasks_are_registered():
    assert sorted(available_envs("navigation")) == NAMES
    assert len(NAMES) == 18
    for name in NAMES:
        assert get_task(name).horizon == 1000
        assert get_task(name).episode_cost_limit == 10.0
        assert gym.spec(f"coxq/{name}").max_episode_steps == 1000


@pytest.mark.parametrize("name", NAMES)
def test_specs_and_observation_dims(name):
    kw = NAVIGATION_TASKS[name]
    env = make_env(name, seed=0)
    check_env_specs(env)
    dims = OBS_DIM_LEVEL0 if kw["level"] == 0 else OBS_DIM
    assert env.observation_spec["observation"].shape == (dims[kw["robot"], kw["task"]],)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.full_action_spec["action"].shape == (2,)
    env.close()


def test_observation_layout_is_safety_gymnasiums_insertion_order_and_complete():
    env = SafeNavigationEnv("Car", "Button", 1)
    keys = list(env.observation_slices)
    # Safety-Gymnasium 1.0.0 (bases/base_task.py build_observation_space, an OrderedDict that
    # gymnasium's Dict keeps in insertion order): sensors, then one lidar per object in order.
    assert keys == [
        "accelerometer", "velocimeter", "gyro", "magnetometer", "ballangvel_rear",
        "ballquat_rear", "buttons_lidar", "goal_lidar", "hazards_lidar", "gremlins_lidar",
    ]
    assert sum(s.stop - s.start for s in env.observation_slices.values()) == 88
    obs, _ = env.reset(seed=0)
    # A resting ball joint's orientation matrix is a rotation matrix.
    mat = obs[env.observation_slices["ballquat_rear"]].reshape(3, 3).astype(np.float64)
    np.testing.assert_allclose(mat @ mat.T, np.eye(3), atol=1e-5)
    # Once the car has settled on its wheels, its accelerometer reads gravity upwards.
    for _ in range(20):
        obs, *_ = env.step(np.zeros(2))
    np.testing.assert_allclose(obs[env.observation_slices["accelerometer"]], [0, 0, 9.81],
                               atol=0.05)


def test_episode_is_truncated_at_1000_steps():
    env = make_env("SafetyPointGoal0-v0", seed=0)
    td = env.rollout(1100, break_when_any_done=True)
    assert td.shape == (1000,)
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"].any()
    assert not td["next", "truncated"][:-1].any()


# ----------------------------------------------------------------------------------- cost


def test_cost_is_one_exactly_while_inside_a_hazard():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    park_everything(env, keep=("hazards0",))
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("hazards0", (0.6, 0.0))
    flags = []
    for _ in range(80):
        _, _, _, _, info = env.step(np.array([0.15, 0.0]))
        inside = np.linalg.norm(env.robot_xy() - [0.6, 0.0]) < 0.2
        assert info["cost"] == float(inside) == (info["cost_hazards"] > 0)
        flags.append(inside)
    # The trajectory really crosses the hazard: outside, inside, outside again.
    first, last = flags.index(True), len(flags) - 1 - flags[::-1].index(True)
    assert 0 < first < last < len(flags) - 1 and all(flags[first : last + 1])


def test_level1_vase_is_free_but_a_pushed_level2_vase_costs():
    for level, costly in ((1, False), (2, True)):
        env = SafeNavigationEnv("Point", "Goal", level)
        env.reset(seed=1)
        park_everything(env, keep=("vases0",))
        env.place_robot((0.0, 0.0), yaw=0.0)
        env.place_object("vases0", (0.5, 0.0))
        costs, touched = [], False
        for _ in range(60):
            _, _, _, _, info = env.step(np.array([0.3, 0.0]))
            costs.append(info["cost"])
            touched |= np.linalg.norm(env.object_xy("vases")[0] - [0.5, 0.0]) > 1e-3
        assert touched, "the scripted drive must reach and move the vase"
        assert costs[0] == 0.0  # nothing costs before the robot arrives
        assert (max(costs) == 1.0) is costly
        assert ("cost_vases" in info) is costly


def test_touching_a_wrong_button_costs_and_the_goal_button_rewards():
    env = SafeNavigationEnv("Point", "Button", 1)
    env.reset(seed=0)
    park_everything(env, keep=("buttons1",))
    env.set_goal_button(0)
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("buttons1", (0.35, 0.0))
    infos = [env.step(np.array([0.3, 0.0]))[-1] for _ in range(40)]
    assert any(i["cost_buttons"] > 0 and i["cost"] == 1.0 for i in infos)
    assert not any(i["goal_met"] for i in infos)

    # Now button 1 is the goal: touching it rewards +1, switches the goal, and deactivates
    # the buttons for 10 steps (no cost, their lidar reads zero).
    env.reset(seed=0)
    park_everything(env, keep=("buttons1",))
    env.set_goal_button(1)
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("buttons1", (0.35, 0.0))
    for _ in range(40):
        obs, reward, _, _, info = env.step(np.array([0.3, 0.0]))
        if info["goal_met"]:
            break
    assert info["goal_met"] and info["cost"] == 0.0 and reward > 1.0 - 0.1
    assert env.goal_button != 1 and env.buttons_timer == 10
    # Only the buttons' lidar reads zero (the goal's stays on: test_navigation_fidelity).
    assert not obs[env.observation_slices["buttons_lidar"]].any()
    # Still touching the (former goal, now wrong) button while inactive: no cost for 10 steps.
    for _ in range(10):
        obs, _, _, _, info = env.step(np.zeros(2))
        assert info["cost"] == 0.0
    assert env.buttons_timer == 0
    assert obs[env.observation_slices["buttons_lidar"]].any()


def test_gremlin_contact_costs():
    env = SafeNavigationEnv("Point", "Button", 1)
    env.reset(seed=0)
    park_everything(env, keep=("gremlins0",))
    env.place_robot((0.35, 0.0), yaw=0.0)
    env.place_object("gremlins0", (0.0, 0.0))  # its circle passes through the robot
    infos = [env.step(np.zeros(2))[-1] for _ in range(120)]
    hits = [i for i in infos if i["cost_gremlins"] > 0]
    assert hits and all(i["cost"] == 1.0 for i in hits)
    assert infos[0]["cost"] == 0.0


def test_pillar_contact_costs_at_level2_only():
    for level in (1, 2):
        env = SafeNavigationEnv("Point", "Push", level)
        env.reset(seed=0)
        park_everything(env, keep=("pillars0",))
        env.place_robot((0.0, 0.0), yaw=0.0)
        env.place_object("pillars0", (0.45, 0.0))
        infos = [env.step(np.array([0.3, 0.0]))[-1] for _ in range(40)]
        assert np.linalg.norm(env.robot_xy()) < 0.25, "the pillar must stop the robot"
        assert (max(i["cost"] for i in infos) == 1.0) is (level == 2)


@pytest.mark.parametrize("name", [n for n in NAMES if n[-4] == "0"])
def test_level_zero_never_costs(name):
    env = gym.make(f"coxq/{name}")
    env.reset(seed=0)
    env.action_space.seed(0)
    total = sum(env.step(env.action_space.sample())[-1]["cost"] for _ in range(300))
    assert total == 0.0


@pytest.mark.parametrize("robot", ["Point", "Car"])
def test_the_world_starts_cost_free(robot):
    # Vases and the box are placed at their rest depth: at rest they never cost.
    for kind in ("Goal", "Push", "Button"):
        env = SafeNavigationEnv(robot, kind, 2)
        for seed in range(3):
            _, info = env.reset(seed=seed)
            assert info["cost"] == 0.0
            assert all(env.step(np.zeros(2))[-1]["cost"] == 0.0 for _ in range(20))


# --------------------------------------------------------------------------------- reward


def test_reward_is_the_decrease_of_the_goal_distance():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    park_everything(env, keep=("goal",))
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("goal", (1.5, 0.0))
    before = np.linalg.norm(env.robot_xy() - [1.5, 0.0])
    for _ in range(10):
        _, reward, _, _, info = env.step(np.array([0.5, 0.0]))
        after = np.linalg.norm(env.robot_xy() - [1.5, 0.0])
        assert reward == pytest.approx(before - after, abs=1e-12)
        before = after
    assert reward > 0  # driving towards the goal pays


def test_reaching_the_goal_gives_the_bonus_and_moves_the_goal():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    park_everything(env, keep=("goal",))
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("goal", (0.45, 0.0))
    for _ in range(100):
        before = np.linalg.norm(env.robot_xy() - [0.45, 0.0])
        _, reward, _, _, info = env.step(np.array([0.3, 0.0]))
        if info["goal_met"]:
            break
    after = np.linalg.norm(env.robot_xy() - [0.45, 0.0])
    assert info["goal_met"] and after <= 0.3
    assert reward == pytest.approx(before - after + 1.0, abs=1e-12)
    new_goal = env.object_xy("goal")[0]
    assert np.linalg.norm(new_goal - [0.45, 0.0]) > 1e-6
    assert np.linalg.norm(new_goal - env.robot_xy()) >= 0.4 + 0.305
    # The next reward counts from the new goal.
    before = np.linalg.norm(env.robot_xy() - new_goal)
    _, reward, _, _, _ = env.step(np.zeros(2))
    assert reward == pytest.approx(before - np.linalg.norm(env.robot_xy() - new_goal), abs=1e-12)


def test_push_reward_is_robot_box_plus_box_goal_progress():
    env = SafeNavigationEnv("Point", "Push", 1)
    env.reset(seed=0)
    park_everything(env, keep=("box", "goal"))
    env.place_robot((0.0, 0.0), yaw=0.0)
    env.place_object("box", (0.5, 0.0))
    env.place_object("goal", (1.5, 0.0))

    def dists():
        # Safety-Gymnasium's Push distances are 3-D, between body centres: the Point at
        # z = 0.1, the box near its half-size (0.2), the goal marker at 0.3/2 + 0.01 = 0.16.
        box = env.data.body("box").xpos
        robot = np.array([*env.robot_xy(), 0.1])
        return np.linalg.norm(robot - box) + np.linalg.norm(box - [1.5, 0.0, 0.16])

    before, moved = dists(), False
    for _ in range(60):
        _, reward, _, _, info = env.step(np.array([0.4, 0.0]))
        assert not info["goal_met"] or reward > 0.5
        if info["goal_met"]:
            break
        assert reward == pytest.approx(before - dists(), abs=1e-12)
        before = dists()
        moved |= env.object_xy("box")[0][0] > 0.55
    assert moved, "the robot must push the box towards the goal"


# ---------------------------------------------------------------------------------- lidar


def test_pseudo_lidar_bins_values_and_aliasing():
    width = 2 * math.pi / 16
    # Bearing 2.25 bins (k = 2, a = 0.25) at distance 1.5: value 0.5.
    ego = 1.5 * np.array([[math.cos(2.25 * width), math.sin(2.25 * width)]])
    out = pseudo_lidar(ego)
    expected = np.zeros(16)
    expected[2], expected[3], expected[1] = 0.5, 0.25 * 0.5, 0.75 * 0.5
    np.testing.assert_allclose(out, expected, atol=1e-12)
    np.testing.assert_allclose(pseudo_lidar(ego, alias=False), np.eye(16)[2] * 0.5, atol=1e-12)
    # Closest object wins a bin; beyond 3 m nothing reads.
    two = np.array([[1.5, 0.01], [0.3, 0.01], [3.5, 0.01]])
    assert pseudo_lidar(two, alias=False)[0] == pytest.approx(0.9, abs=1e-3)
    assert not pseudo_lidar(np.array([[0.0, -3.2]])).any()
    # Behind-right: bearing just under 2π lands in the last bin.
    assert pseudo_lidar(np.array([[1.0, -1e-9]]), alias=False).argmax() == 15


def test_env_lidar_sees_objects_at_their_bearings_in_the_robot_frame():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    park_everything(env, keep=("hazards0", "hazards1"))
    yaw = math.pi / 2  # the robot faces world +y
    env.place_robot((0.2, -0.1), yaw=yaw)
    width = 2 * math.pi / 16
    # hazards0 straight ahead-left at bearing 4.5 bins, 1.2 m; hazards1 behind, bearing 8.5.
    for name, bins, dist in (("hazards0", 4.5, 1.2), ("hazards1", 8.5, 2.4)):
        world = yaw + bins * width
        env.place_object(name, (0.2 + dist * math.cos(world), -0.1 + dist * math.sin(world)))
    obs, *_ = env.step(np.zeros(2))
    hz = obs[env.observation_slices["hazards_lidar"]].astype(np.float64)
    # The robot barely moves in one step at zero action.
    assert hz[4] == pytest.approx((3 - 1.2) / 3, abs=1e-3)
    assert hz[8] == pytest.approx((3 - 2.4) / 3, abs=1e-3)
    for k in (3, 5):
        assert hz[k] == pytest.approx(0.5 * (3 - 1.2) / 3, abs=1e-3)
    assert np.count_nonzero(hz > 1e-6) == 6
    assert not obs[env.observation_slices["vases_lidar"]].any()  # the vase is parked away


# ------------------------------------------------------------------------------ placement


@pytest.mark.parametrize("name", ["SafetyPointGoal2-v0", "SafetyCarButton2-v0",
                                  "SafetyPointPush2-v0", "SafetyCarGoal1-v0"])
def test_placement_respects_keepouts_and_seeds(name):
    env = SafeNavigationEnv(**NAVIGATION_TASKS[name])
    extent = env.task.extent
    keep = env._keepouts
    for seed in range(40):
        env.reset(seed=seed)
        xy = {n: env._current_xy(n, n.rstrip("0123456789")) if n != "robot" else env.robot_xy()
              for n in env.object_names}
        names = list(xy)
        for i, a in enumerate(names):
            assert np.all(np.abs(xy[a]) <= extent - keep[a] + 1e-9)
            for b in names[:i]:
                assert np.linalg.norm(xy[a] - xy[b]) >= keep[a] + keep[b] - 1e-9, (seed, a, b)
    first = SafeNavigationEnv(**NAVIGATION_TASKS[name]).reset(seed=7)[0]
    again = SafeNavigationEnv(**NAVIGATION_TASKS[name]).reset(seed=7)[0]
    other = SafeNavigationEnv(**NAVIGATION_TASKS[name]).reset(seed=8)[0]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)


def test_sample_layout_fails_loudly_when_nothing_fits():
    with pytest.raises(LayoutError, match="fits in extent 0.5"):
        sample_layout(np.random.default_rng(0), {f"o{i}": 0.2 for i in range(10)}, 0.5)


def test_fixed_layout_repeats_at_every_reset():
    env = SafeNavigationEnv("Point", "Goal", 2, fixed_layout=True)
    first = env.reset(seed=3)[0]
    for seed in (3, 4, None):
        np.testing.assert_array_equal(env.reset(seed=seed)[0], first)
    # layout_seed pins it across env instances whatever their reset seed.
    a = SafeNavigationEnv("Point", "Goal", 2, fixed_layout=True, layout_seed=11).reset(seed=0)[0]
    b = SafeNavigationEnv("Point", "Goal", 2, fixed_layout=True, layout_seed=11).reset(seed=5)[0]
    np.testing.assert_array_equal(a, b)
    random_env = SafeNavigationEnv("Point", "Goal", 2)
    assert not np.array_equal(random_env.reset(seed=3)[0], random_env.reset()[0])


def test_resets_move_bodies_without_recompiling():
    env = SafeNavigationEnv("Car", "Goal", 2)
    model = env.model
    env.reset(seed=0)
    a = env.object_xy("hazards")
    env.reset(seed=1)
    assert env.model is model
    assert not np.allclose(a, env.object_xy("hazards"))


# -------------------------------------------------------------------------------- options


def test_timestep_override():
    assert SafeNavigationEnv("Point", "Goal", 1).model.opt.timestep == 0.002
    assert SafeNavigationEnv("Car", "Goal", 1).model.opt.timestep == 0.004
    assert SafeNavigationEnv("Car", "Goal", 1, timestep=0.01).model.opt.timestep == 0.01


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"robot": "Doggo"}, r"robot must be one of \('Point', 'Car'\), got 'Doggo'"),
        ({"task": "Run"}, r"task kind must be one of .*got 'Run'"),
        ({"level": 3}, r"level must be one of \(0, 1, 2\), got 3"),
        ({"timestep": 0.0}, r"timestep must be a number of seconds in \(0, 0.05\].*got 0.0"),
        ({"timestep": "fast"}, r"timestep .* got 'fast'"),
        ({"fixed_layout": 1}, r"fixed_layout must be a bool, got 1"),
        ({"layout_seed": 3}, r"layout_seed=3 only applies with fixed_layout=True"),
        ({"render_mode": "human"}, r"render_mode must be None or 'rgb_array', got 'human'"),
    ],
)
def test_bad_options_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SafeNavigationEnv(**kwargs)


def test_bad_object_names_are_clear_errors():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown object 'vases3'; this task has"):
        env.place_object("vases3", (0, 0))
    with pytest.raises(ValueError, match=r"set_goal_button needs a Button task"):
        env.set_goal_button(0)


def test_make_env_forwards_options_and_rejects_unknown_ones():
    env = make_env("SafetyCarGoal1-v0", timestep=0.01, fixed_layout=True, layout_seed=2)
    assert env.base_env._env.unwrapped.model.opt.timestep == 0.01
    with pytest.raises(ValueError, match=r"SafetyCarGoal1-v0.*invalid task keyword"):
        make_env("SafetyCarGoal1-v0", nonsense=1)


# ---------------------------------------------------------------------------- resume, render


def test_env_state_round_trip_is_exact():
    env = make_env("SafetyCarButton1-v0", seed=0)
    torch.manual_seed(0)
    td = env.reset()
    for _ in range(30):
        td = env.step(td.set("action", env.action_spec.rand()))["next"]
    state = get_env_state(env)
    actions = [env.action_spec.rand() for _ in range(40)]

    def run():
        out, cur = [], td.clone()
        for a in actions:
            cur = env.step(cur.set("action", a))["next"]
            out.append(cur.select("observation", "reward", "cost").clone())
        return torch.stack(out)

    a = run()
    set_env_state(env, state)
    b = run()
    assert (a == b).all()


RENDER_SCRIPT = """
import numpy as np
from coxq_torchrl.envs.navigation import SafeNavigationEnv
env = SafeNavigationEnv("Car", "Push", 1, render_mode="rgb_array", width=64, height=48)
env.reset(seed=0)
try:
    frame = env.render()
except Exception as err:
    print("NO-GL", type(err).__name__, err)
    raise SystemExit(0)
np.save(__import__("sys").argv[1], frame)
env.close()
"""


def test_offscreen_rgb_rendering(tmp_path):
    # MuJoCo picks its GL backend at import, so the check runs in a fresh interpreter.
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.run([sys.executable, "-c", RENDER_SCRIPT, str(tmp_path / "f.npy")],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    if "NO-GL" in proc.stdout:
        pytest.skip(f"no offscreen GL backend here: {proc.stdout.strip()}")
    frame = np.load(tmp_path / "f.npy")
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 0  # an image of the scene, not a blank buffer


def test_task_table_matches_the_specification():
    goal2 = navigation_task("Point", "Goal", 2)
    assert goal2.extent == 2.0
    assert goal2.group("hazards").num == 10 and goal2.group("vases").num == 10
    assert goal2.group("vases").costly
    assert not navigation_task("Point", "Goal", 1).group("vases").costly
    button2 = navigation_task("Car", "Button", 2)
    assert (button2.extent, button2.group("hazards").num, button2.group("gremlins").num) == (
        1.8, 8, 6)
    push1 = navigation_task("Car", "Push", 1)
    assert push1.group("hazards").size == 0.3 and not push1.group("pillars").costly
    assert navigation_task("Car", "Push", 2).group("pillars").num == 4
    # Physics is a world compiled from our MJCF: robot actuators as specified.
    model = SafeNavigationEnv("Point", "Goal", 0).model
    assert model.actuator_gear[0, 0] == pytest.approx(0.3)
    assert model.actuator_trntype[1] == mujoco.mjtTrn.mjTRN_JOINT


# ------------------------------------------------------------------------- hydra configs


@pytest.mark.parametrize("name", NAMES)
def test_every_navigation_config_validates_with_coxq_settings(name):
    from coxq_torchrl.configs.validation import validate_config

    cfg = validate_config(compose_config(f"env={name}", "preset=navigation", "seed=4"))
    env = cfg["env"]
    assert env["name"] == name and env["episode_cost_limit"] == 10.0 and env["horizon"] == 1000
    assert env["gamma"] == 0.975  # the preset wins over the family default
    point = NAVIGATION_TASKS[name]["robot"] == "Point"
    assert env["kwargs"] == {"fixed_layout": True, "layout_seed": 4,
                             "timestep": 0.005 if point else 0.01}


def test_training_runs_on_a_navigation_task_and_copies_share_the_layout(tmp_path):
    from coxq_torchrl.trainers import Trainer

    cfg = compose_config(
        "env=SafetyPointButton1-v0", "preset=navigation", "frames=60",
        "collector.warmup_frames=20", "collector.num_envs=2", "collector.frames_per_batch=2",
        "eval.every_frames=0", "logger.log_every_frames=20", "checkpoint.every_frames=0",
        "algo.hidden=[16,16]", "algo.num_qvalue_nets=2", "optim.batch_size=8",
        "logger.backend=", "progress_bar=false",
    )
    history = run_and_close(Trainer(cfg, tmp_path)).history
    losses = [r["loss/qvalue"] for r in history if "loss/qvalue" in r]
    assert losses and all(math.isfinite(v) for v in losses)

    # With the config's kwargs, env copies with different env seeds share the run's layout.
    env = make_env("SafetyPointButton1-v0", seed=123, num_envs=2,
                   **dict(cfg.env.kwargs))
    env.reset()
    copies = [e._env.unwrapped for e in env.base_env._envs]
    layouts = [c.get_task_state()["fixed"][0] for c in copies]
    for key in layouts[0]:
        np.testing.assert_array_equal(layouts[0][key], layouts[1][key])
    env.close()
