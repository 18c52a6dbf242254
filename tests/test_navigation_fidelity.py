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
