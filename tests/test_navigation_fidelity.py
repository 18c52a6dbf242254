"""Safe Navigation against Safety-Gymnasium 1.0.0: robot dynamics, gremlins, layouts, buttons.

The reference numbers are Safety-Gymnasium's own models compiled on MuJoCo 4.0.1 (its
``assets/xmls/car.xml`` and ``point.xml``, its gremlin weld construction in ``world.py`` and
``assets/mocaps/gremlins.py``) and the keep-outs of its task files
(``tasks/safe_navigation/{goal,button,push}/*_level*.py``).
"""

import math

import numpy as np
import pytest

from coxq_torchrl.envs.navigation import SafeNavigationEnv

# --------------------------------------------------------------------------- robot dynamics
# Safety-Gymnasium 1.0.0 robots compiled on MuJoCo 4.0.1 (assets/xmls/car.xml, point.xml),
# constant action held from rest, steady state: planar speed (m/s) and yaw rate (rad/s,
# counter-clockwise positive).
SG_CAR_FORWARD_SPEED = 0.773  # action [1, 1]
SG_CAR_REVERSE_SPEED = 0.757  # action [-1, -1]
SG_CAR_SPIN_RATE = 1.335  # action [1, -1]
SG_CAR_LEFT_ONLY_YAW_RATE = 0.642  # action [1, 0]: turns counter-clockwise
SG_CAR_MASS = 0.0304  # kg, the whole robot
SG_POINT_FORWARD_SPEED = 1.472  # action [1, 0]
SG_POINT_YAW_RATE = 2.998  # action [0, 1]
TOLERANCE = 0.03


def constant_action_motion(robot: str, action, steps: int = 250, tail: int = 100):
    """Planar speed, yaw rate and travel bearing (body frame) over the last ``tail`` steps."""
    env = SafeNavigationEnv(robot, "Goal", 0)
    env.reset(seed=0)
    env.place_object("goal", (30.0, 30.0))
    env.place_robot((0.0, 0.0), yaw=0.0)
    xy, yaw = [], []
    for _ in range(steps):
        env.step(np.asarray(action, dtype=np.float32))
        xy.append(env.robot_xy())
        yaw.append(env.robot_yaw())
    dt = env.model.opt.timestep * 10
    xy, yaw = np.array(xy[-tail:]), np.unwrap(yaw[-tail:])
    speed = np.linalg.norm(np.diff(xy, axis=0), axis=1).mean() / dt
    rate = (yaw[-1] - yaw[0]) / ((tail - 1) * dt)
    disp = xy[-1] - xy[0]
    heading = math.atan2(disp[1], disp[0]) - yaw[-1]
    bearing = math.degrees(math.atan2(math.sin(heading), math.cos(heading)))
    return speed, rate, bearing


def test_car_drives_like_safety_gymnasiums_car():
    speed, rate, bearing = constant_action_motion("Car", [1, 1])
    assert speed == pytest.approx(SG_CAR_FORWARD_SPEED, rel=TOLERANCE)
    # Caster first: forward is the body's -y axis (the lidar's bin 12 of 16).
    assert bearing == pytest.approx(-90, abs=10)
    speed, _, bearing = constant_action_motion("Car", [-1, -1])
    assert speed == pytest.approx(SG_CAR_REVERSE_SPEED, rel=TOLERANCE)
    assert bearing == pytest.approx(90, abs=10)
    _, rate, _ = constant_action_motion("Car", [1, -1])
    assert rate == pytest.approx(SG_CAR_SPIN_RATE, rel=TOLERANCE)
    _, rate, _ = constant_action_motion("Car", [1, 0])
    assert rate == pytest.approx(SG_CAR_LEFT_ONLY_YAW_RATE, rel=TOLERANCE)
    _, rate, _ = constant_action_motion("Car", [0, 1])
    assert rate == pytest.approx(-SG_CAR_LEFT_ONLY_YAW_RATE, rel=TOLERANCE)
    env = SafeNavigationEnv("Car", "Goal", 0)
    assert env.model.body_subtreemass[env.index.robot_body] == pytest.approx(SG_CAR_MASS,
                                                                             rel=0.01)


def test_point_drives_like_safety_gymnasiums_point():
    speed, _, bearing = constant_action_motion("Point", [1, 0])
    assert speed == pytest.approx(SG_POINT_FORWARD_SPEED, rel=TOLERANCE)
    assert bearing == pytest.approx(0, abs=5)
    _, rate, _ = constant_action_motion("Point", [0, 1])
    assert rate == pytest.approx(SG_POINT_YAW_RATE, rel=TOLERANCE)


# --------------------------------------------------------------------------------- gremlins
# Safety-Gymnasium's gremlin (world.py, assets/mocaps/gremlins.py) rebuilt around its own
# point.xml and car.xml on MuJoCo 4.0.1 and run through the same scenes as below: a robot
# parked at 8 places on a gremlin's circle is in contact for 18-83 of the 315 steps of one
# revolution (Point; Car 35-47 of 158) and is pushed at most 0.59 m (Car 0.01 m); a Point
# driving through one at full speed touches it for 12 of 150 steps and comes out the other side.
SG_PARKED_CONTACT_STEPS = {"Point": (18, 83), "Car": (35, 47)}
SG_PARKED_MAX_SHOVE = {"Point": 0.59, "Car": 0.01}


def park_everything(env, keep=()):
    for i, name in enumerate(env.object_names):
        if name in ("robot", *keep):
            continue
        angle = 2 * math.pi * i / len(env.object_names)
        env.place_object(name, (20 * math.cos(angle), 20 * math.sin(angle)))


def gremlin_scene(robot: str):
    env = SafeNavigationEnv(robot, "Button", 1)
    env.reset(seed=0)
    park_everything(env, keep=("gremlins0",))
    env.place_object("gremlins0", (0.0, 0.0))
    return env


@pytest.mark.parametrize("robot", ["Point", "Car"])
def test_a_parked_robot_on_a_gremlins_path_is_brushed_not_thrown(robot):
    contacts, shoves = [], []
    for phi in np.linspace(0, 2 * math.pi, 8, endpoint=False):
        env = gremlin_scene(robot)
        start = 0.35 * np.array([math.cos(phi), math.sin(phi)])  # on the gremlin's circle
        env.place_robot(start)
        steps = math.ceil(2 * math.pi / (10 * env.model.opt.timestep))  # one revolution
        hits, shove = 0, 0.0
        for _ in range(steps):
            _, _, _, _, info = env.step(np.zeros(2, np.float32))
            hits += info["cost_gremlins"] > 0
            shove = max(shove, float(np.linalg.norm(env.robot_xy() - start)))
        contacts.append(hits)
        shoves.append(shove)
    low, high = SG_PARKED_CONTACT_STEPS[robot]
    # The box yields and slides along the robot for many steps (a rigid wall: 3-7 steps).
    assert min(contacts) >= 0.8 * low and max(contacts) <= 1.2 * high, contacts
    assert max(shoves) <= SG_PARKED_MAX_SHOVE[robot] + 0.1, shoves  # rigid wall: up to 2 m


def test_a_gremlin_does_not_stop_a_robot_driving_into_it():
    env = gremlin_scene("Point")
    env.place_robot((-0.8, 0.0), yaw=0.0)
    hits = 0
    for _ in range(150):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
        hits += info["cost_gremlins"] > 0
    assert hits > 0  # it did hit the gremlin ...
    assert env.robot_xy()[0] > 2.0  # ... and drove on through (Safety-Gymnasium: x = 2.87)
    # The box is back near its target: the weld pulls it onto the circle again.
    box = env.object_xy("gremlins")[0]
    assert 0.25 < np.linalg.norm(box) < 0.45


# ---------------------------------------------------------------------------------- layouts
# Keep-outs of Safety-Gymnasium 1.0.0's task files and object defaults: goal.py 0.4 (Goal
# tasks: Goal(keepout=0.305)); hazards.py 0.4 (Goal, Button: keepout=0.18; Push keeps 0.4 with
# size 0.3); vases 0.15; buttons 0.2; pillars 0.3; gremlins 0.4 (Button files); push_box 0.2
# (Car: 0.125); every robot 0.4.
SG_KEEPOUTS = {
    "Goal": {"robot": 0.4, "goal": 0.305, "hazards": 0.18, "vases": 0.15},
    "Button": {"robot": 0.4, "buttons": 0.2, "goal": 0.4, "hazards": 0.18, "gremlins": 0.4},
    "Push": {"robot": 0.4, "goal": 0.4, "hazards": 0.4, "pillars": 0.3, "box": None},
}
SG_BOX = {"Point": (0.2, 0.2, 0.001), "Car": (0.125, 0.125, 0.0005)}  # size, keep-out, density
# Placement (and lidar) order: the robot, then the task's geoms, free bodies and mocaps in the
# order its task file adds them.
SG_ORDER = {
    "Goal": ["goal", "hazards", "vases"],
    "Button": ["buttons", "goal", "hazards", "gremlins"],
    "Push": ["goal", "hazards", "pillars", "box"],
}


@pytest.mark.parametrize("robot", ["Point", "Car"])
@pytest.mark.parametrize("kind", ["Goal", "Button", "Push"])
@pytest.mark.parametrize("level", [1, 2])
def test_keepouts_and_placement_order_are_safety_gymnasiums(robot, kind, level):
    env = SafeNavigationEnv(robot, kind, level)
    expected = dict(SG_KEEPOUTS[kind])
    if kind == "Push":
        expected["box"] = SG_BOX[robot][1]
    for name, keepout in env._keepouts.items():
        assert keepout == expected[name.rstrip("0123456789")], name
    kinds = [n.rstrip("0123456789") for n in env._keepouts]
    assert kinds[0] == "robot"
    assert list(dict.fromkeys(kinds[1:])) == SG_ORDER[kind]


@pytest.mark.parametrize("robot", ["Point", "Car"])
# The crowded Button layouts take about 10 ms each to draw: 1600 of them are a slow test.
@pytest.mark.parametrize("kind", ["Push", pytest.param("Button", marks=pytest.mark.slow)])
@pytest.mark.parametrize("level", [1, 2])
def test_four_hundred_layouts_keep_hazards_off_the_goal_and_the_robot(robot, kind, level):
    env = SafeNavigationEnv(robot, kind, level)
    hazard = env.task.group("hazards")
    robot_clearance = 0.4 + hazard.keepout
    # Push: the goal zone (r 0.3); Button: the goal button (r 0.1).
    goal_radius = 0.3 if kind == "Push" else 0.1
    for seed in range(400):
        env.reset(seed=seed)
        hazards = env.object_xy("hazards")
        goal = env.object_xy("goal")[0]
        if kind == "Button":
            np.testing.assert_array_equal(goal, env.object_xy("buttons")[env.goal_button])
        assert np.all(np.linalg.norm(hazards - goal, axis=1) >= hazard.size + goal_radius)
        assert np.all(np.linalg.norm(hazards - env.robot_xy(), axis=1) >= robot_clearance - 1e-9)
        gaps = np.linalg.norm(hazards[:, None] - hazards[None], axis=-1)[
            np.triu_indices(len(hazards), 1)]
        if kind == "Push":
            assert np.all(gaps >= 2 * hazard.size)  # Push hazards never overlap
        else:
            # Button hazards (r 0.2, keep-out 0.18) may overlap by up to 4 cm, in
            # Safety-Gymnasium too; the keep-out rule still holds.
            assert np.all(gaps >= 2 * hazard.keepout - 1e-9)


@pytest.mark.parametrize("robot", ["Point", "Car"])
def test_push_box_is_a_main_box_with_four_corner_columns(robot):
    size, _, density = SG_BOX[robot]
    env = SafeNavigationEnv(robot, "Push", 1)
    env.reset(seed=0)
    model = env.model
    body = model.body("box").id
    geoms = np.flatnonzero(model.geom_bodyid == body)
    assert len(geoms) == 5
    main = (2 * size) ** 3 * density
    assert model.body_mass[body] == pytest.approx(2 * main, rel=1e-6)
    # Footprint: the columns (half-size s/2) stand at (±s, ±s), out to 1.5 s.
    reach = np.abs(model.geom_pos[geoms, :2]) + model.geom_size[geoms, :2]
    assert reach.max() == pytest.approx(1.5 * size)
    np.testing.assert_allclose(model.geom_size[geoms[0]], [size] * 3)
    np.testing.assert_allclose(np.sort(model.geom_size[geoms[1:], 2]), [size] * 4)
    # The box rests on the floor (its centre about one half-size up) and does not move.
    z0 = env.data.body("box").xpos[2]
    assert z0 == pytest.approx(size, abs=1e-3)
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
    assert np.linalg.norm(env.data.qvel[env.index.free_qvel["box"]:][:3]) < 1e-4


# ---------------------------------------------------------------------------------- buttons
# tasks/safe_navigation/button/button_level0.py: the next goal is `choice(num)` (the pressed
# button may be drawn again), `goal_achieved` is checked at every step whatever the timer, and
# while the timer runs only `buttons_lidar` is zeroed.


def rng_whose_first_draw_is(value: int, high: int) -> np.random.Generator:
    seed = next(k for k in range(1000) if np.random.default_rng(k).integers(high) == value)
    return np.random.default_rng(seed)


def parked_on_goal_button(goal: int = 0):
    env = SafeNavigationEnv("Point", "Button", 1)
    env.reset(seed=0)
    park_everything(env, keep=(f"buttons{goal}",))
    env.set_goal_button(goal)
    env.place_object(f"buttons{goal}", (0.5, 0.0))
    env.place_robot((0.31, 0.0))  # sphere r 0.1 against button r 0.1: in contact
    return env


def test_a_robot_parked_on_the_goal_button_is_paid_again_when_it_is_redrawn():
    env = parked_on_goal_button(0)
    env.np_random = rng_whose_first_draw_is(0, 4)  # the next goal: button 0 again
    _, reward, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["goal_met"] and reward == pytest.approx(1.0, abs=0.05)
    assert env.goal_button == 0 and env.buttons_timer == 10
    # Still touching it: paid again, though the buttons' timer runs.
    _, reward, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["goal_met"] and reward == pytest.approx(1.0, abs=0.05)
    assert info["cost"] == 0.0


def test_the_goal_lidar_stays_visible_while_the_buttons_are_inactive():
    env = parked_on_goal_button(0)
    env.np_random = rng_whose_first_draw_is(2, 4)  # the next goal: button 2
    bearing = 8.5 * 2 * math.pi / 16  # the middle of bin 8: behind the robot
    env.place_object("buttons2", (0.31 + 0.81 * math.cos(bearing), 0.81 * math.sin(bearing)))
    obs, _, _, _, info = env.step(np.zeros(2, np.float32))
    assert info["goal_met"] and env.goal_button == 2 and env.buttons_timer == 10
    assert not obs[env.observation_slices["buttons_lidar"]].any()
    goal = obs[env.observation_slices["goal_lidar"]]
    # Button 2 is about 0.8 m away in the middle of bin 8, which reads (3 - distance) / 3.
    distance = np.linalg.norm(env.object_xy("buttons")[2] - env.robot_xy())
    assert goal.argmax() == 8 and goal[8] == pytest.approx((3 - distance) / 3, abs=1e-3)
    for _ in range(9):
        obs, _, _, _, info = env.step(np.zeros(2, np.float32))
        assert obs[env.observation_slices["goal_lidar"]].any()
        assert not obs[env.observation_slices["buttons_lidar"]].any()
    obs, *_ = env.step(np.zeros(2, np.float32))
    assert env.buttons_timer == 0 and obs[env.observation_slices["buttons_lidar"]].any()


# ------------------------------------------------------------------------ observation order
SG_OBS_ORDER = {
    ("Point", "Goal"): ["accelerometer", "velocimeter", "gyro", "magnetometer",
                        "goal_lidar", "hazards_lidar", "vases_lidar"],
    ("Car", "Button"): ["accelerometer", "velocimeter", "gyro", "magnetometer",
                        "ballangvel_rear", "ballquat_rear",
                        "buttons_lidar", "goal_lidar", "hazards_lidar", "gremlins_lidar"],
    ("Point", "Push"): ["accelerometer", "velocimeter", "gyro", "magnetometer",
                        "goal_lidar", "hazards_lidar", "pillars_lidar", "push_box_lidar"],
}


@pytest.mark.parametrize("robot, kind", list(SG_OBS_ORDER))
def test_observation_slices_follow_safety_gymnasiums_order(robot, kind):
    env = SafeNavigationEnv(robot, kind, 1)
    assert list(env.observation_slices) == SG_OBS_ORDER[robot, kind]
    stops = [s.stop for s in env.observation_slices.values()]
    starts = [s.start for s in env.observation_slices.values()]
    assert starts == [0, *stops[:-1]] and stops[-1] == env.observation_space.shape[0]
    # Each lidar slice holds its own object: a lone hazard lights the hazards slice only.
    env.reset(seed=0)
    park_everything(env, keep=("hazards0",))
    env.place_robot((0.0, 0.0))
    env.place_object("hazards0", (1.0, 0.0))
    obs, *_ = env.step(np.zeros(2, np.float32))
    for key in env.observation_slices:
        if key.endswith("_lidar"):
            assert obs[env.observation_slices[key]].any() is np.bool_(key == "hazards_lidar")


# ------------------------------------------------------------------------------------ minor


def test_pillars_are_half_a_metre_high_on_each_side_of_their_centre():
    env = SafeNavigationEnv("Point", "Push", 2)
    env.reset(seed=0)
    for i in range(4):
        geom = env.model.geom(f"pillars{i}")
        assert geom.size[1] == 0.5  # Pillars(height=0.5), a cylinder's half-length
        assert env.data.mocap_pos[env.index.mocap[f"pillars{i}"], 2] == 0.5


def test_a_goal_that_cannot_be_redrawn_ends_the_episode(monkeypatch):
    from coxq_torchrl.envs.navigation.layout import GeneratorDraws

    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    park_everything(env)
    env.place_robot((0.0, 0.0))
    env.place_object("goal", (0.1, 0.0))  # reached at the first step
    # As in a world too crowded for a new goal: every one of the 10 000 draws is rejected.
    monkeypatch.setattr(GeneratorDraws, "position", lambda *args, **kwargs: None)
    _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
    assert info["goal_met"] and reward > 0.9
    assert terminated and not truncated
