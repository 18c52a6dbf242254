"""Layouts and first goals: Safety-Gymnasium's goal redraw at reset, and its own random stream.

``data/safety_gymnasium_layouts_seed0.json`` is Safety-Gymnasium 1.0.0's ``world_info.layout``
after ``env.reset(seed=0)`` (its pinned stack: gymnasium 0.28.1, mujoco 2.3.3, numpy 1.23.5),
rounded to 4 decimals, for the 12 level-1/2 tasks: the agent, every object, and the goal (Goal
and Push: the goal as drawn again at reset; Button: the goal marker's layout place).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils import seeding

from coxq_torchrl.envs.navigation import NAVIGATION_TASKS, SafeNavigationEnv
from coxq_torchrl.envs.navigation.layout import GeneratorDraws, first_goal, sample_layout
from coxq_torchrl.envs.navigation.tasks import GREMLIN_TRAVEL

REFERENCE = json.loads(
    (Path(__file__).parent / "data" / "safety_gymnasium_layouts_seed0.json").read_text()
)["layouts"]


def _sg_name(name: str) -> str:
    # Ours: robot, goal, box, hazards3; Safety-Gymnasium's: agent, goal, push_box, hazard3.
    if name in ("robot", "box"):
        return {"robot": "agent", "box": "push_box"}[name]
    if name == "goal":
        return name
    kind, index = re.fullmatch(r"([a-z]+?)s?(\d+)", name).groups()
    return kind + index


def _sg_env(name: str, **kwargs) -> SafeNavigationEnv:
    return SafeNavigationEnv(**NAVIGATION_TASKS[name], layout_rng="safety_gymnasium", **kwargs)


# ------------------------------------------------ a one-draw-at-a-time oracle of the same order
class _Oracle:
    """Safety-Gymnasium 1.0.0's draw order (placements with rejection, yaws, then the goal),
    written a second time as plain loops, one draw at a time, independently of the library's
    batched implementation."""

    def __init__(self, seed: int) -> None:
        self.rs = np.random.RandomState(seed)

    def _draw(self, keepout, extent):
        lo, hi = -extent + keepout, extent - keepout
        return np.array([self.rs.uniform(lo, hi), self.rs.uniform(lo, hi)])

    @staticmethod
    def _valid(xy, keepout, layout, keepouts):
        for other, other_xy in layout.items():
            if np.sqrt(np.sum(np.square(xy - other_xy))) < keepouts[other] + 0.0 + keepout:
                return False
        return True

    def reset(self, keepouts, extent, num_buttons):
        for _ in range(10000):  # build_layout / sample_layout
            layout = {}
            for name, keepout in keepouts.items():
                for _ in range(100):
                    xy = self._draw(keepout, extent)
                    if self._valid(xy, keepout, layout, keepouts):
                        break
                else:
                    break
                layout[name] = xy
            else:
                break
        # The agent's rot, then every object's.
        self.rots = [self.rs.uniform(0, 2 * np.pi) for _ in keepouts]
        if num_buttons:  # build_goal_button
            return layout, int(self.rs.choice(num_buttons))
        del layout["goal"]  # build_goal_position
        for _ in range(10000):
            xy = self._draw(keepouts["goal"], extent)
            if self._valid(xy, keepouts["goal"], layout, keepouts):
                layout["goal"] = xy
                return layout, 0
        raise AssertionError("no goal")


def _oracle_reset(oracle: _Oracle, env: SafeNavigationEnv):
    return oracle.reset(env._keepouts, env.task.extent, env._kind.num_buttons)


# ---------------------------------------------------------------- Safety-Gymnasium's stream
@pytest.mark.parametrize("name", sorted(REFERENCE))
def test_safety_gymnasium_stream_gives_its_seed0_layout(name):
    env = _sg_env(name)
    env.reset(seed=0)
    got = {_sg_name(n): xy for n, xy in env.layout.items()}
    want = REFERENCE[name]
    assert sorted(got) == sorted(want)
    for key, xy in got.items():
        # The reference is rounded to 4 decimals: ours must round to exactly the same.
        assert np.round(xy, 4).tolist() == want[key], key
        assert np.abs(xy - want[key]).max() <= 5e-5 + 1e-12, key
    # The world is where the layout says.
    layout = env.layout
    assert np.array_equal(env.robot_xy(), layout["robot"])
    for kind in ("hazards", "vases", "pillars", "buttons", "box"):
        names = [n for n in layout if re.fullmatch(rf"{kind}\d*", n)]
        if names:
            assert np.array_equal(env.object_xy(kind), np.array([layout[n] for n in names]))
    gremlins = [layout[n] for n in layout if n.startswith("gremlins")]
    if gremlins:  # at time 0 each gremlin sits at its centre + travel * (sin 0, cos 0)
        assert np.allclose(env.object_xy("gremlins") - [0.0, GREMLIN_TRAVEL], gremlins,
                           atol=1e-12)
    if env.task.kind == "Button":
        assert np.array_equal(env.object_xy("goal")[0],
                              env.object_xy("buttons")[env.goal_button])
    else:
        assert np.array_equal(env.object_xy("goal")[0], layout["goal"])


@pytest.mark.parametrize(("name", "seeds"), [
    ("SafetyPointGoal2-v0", (1, 2, 3)),
    ("SafetyCarPush1-v0", (4, 5)),
    ("SafetyPointButton1-v0", (6,)),
])
def test_safety_gymnasium_stream_matches_the_plain_loops_bit_for_bit(name, seeds):
    env = _sg_env(name)
    for seed in seeds:
        env.reset(seed=seed)
        oracle = _Oracle(seed)
        layout, button = _oracle_reset(oracle, env)
        got = env.layout
        assert sorted(got) == sorted(layout)
        for key in layout:
            assert np.array_equal(got[key], layout[key]), (seed, key)
        assert env.goal_button == button
        turn = (env.robot_yaw() - oracle.rots[0]) % (2 * math.pi)
        assert min(turn, 2 * math.pi - turn) < 1e-12  # the Car's comes back from a quaternion
        # The stream stands where Safety-Gymnasium's would: the next draws agree.
        state = env.get_task_state()["safety_gymnasium_stream"]
        assert state[2] == oracle.rs.get_state()[2]
        assert np.array_equal(state[1], oracle.rs.get_state()[1])


def test_the_stream_goes_on_across_resets_and_steps_as_safety_gymnasiums_does():
    env = _sg_env("SafetyPointGoal1-v0")
    env.reset(seed=0)
    for _ in range(5):
        *_, info = env.step(np.zeros(2, np.float32))
        assert not info["goal_met"]
    env.reset()  # no seed: the stream goes on
    oracle = _Oracle(0)
    _oracle_reset(oracle, env)
    skipped = _Oracle(0)
    _oracle_reset(skipped, env)
    for _ in range(5):
        oracle.rs.binomial(10, 1.0)  # each step's frame-skip draw
    want, _ = _oracle_reset(oracle, env)
    without_steps, _ = _oracle_reset(skipped, env)
    got = env.layout
    assert all(np.array_equal(got[k], want[k]) for k in want)
    # The per-step draws matter: without them the second layout differs.
    assert not all(np.array_equal(got[k], without_steps[k]) for k in want)


def test_a_met_goal_is_drawn_from_the_stream_as_safety_gymnasium_draws_it():
    env = _sg_env("SafetyPointGoal1-v0")
    env.reset(seed=0)
    env.place_robot(env.object_xy("goal")[0])  # met at the first step
    state = env.get_task_state()["safety_gymnasium_stream"]
    oracle = _Oracle(0)
    oracle.rs.set_state(state)
    oracle.rs.binomial(10, 1.0)
    *_, info = env.step(np.zeros(2, np.float32))
    assert info["goal_met"]
    layout = {n: env._objects.xy(env._objects.by_name[n]) for n in env.layout if n != "goal"}
    keep = env._keepouts
    for _ in range(10000):
        xy = oracle._draw(keep["goal"], env.task.extent)
        if oracle._valid(xy, keep["goal"], layout, keep):
            break
    assert np.array_equal(env.object_xy("goal")[0], xy)


def test_fixed_layout_replays_safety_gymnasiums_constant_seed_at_every_reset():
    # Safety-Gymnasium's randomize_layout=False re-seeds with 0 at every reset.
    env = _sg_env("SafetyCarPush2-v0", fixed_layout=True, layout_seed=0)
    states = []
    for seed in (3, None, 9):
        env.reset(seed=seed)
        got = {_sg_name(n): np.round(xy, 4).tolist() for n, xy in env.layout.items()}
        assert got == REFERENCE["SafetyCarPush2-v0"]
        states.append(env.get_task_state()["safety_gymnasium_stream"])
        env.step(np.zeros(2, np.float32))
    assert all(np.array_equal(s[1], states[0][1]) and s[2] == states[0][2] for s in states)


def test_the_stream_resumes_from_a_saved_task_state():
    env = _sg_env("SafetyPointGoal1-v0")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    saved = env.get_task_state()
    other = _sg_env("SafetyPointGoal1-v0")
    other.reset(seed=123)
    other.set_task_state(saved)
    assert other._sg.rs.uniform() == env._sg.rs.uniform()


@pytest.mark.parametrize(("kwargs", "reset_seed", "message"), [
    ({"layout_rng": "RandomState"}, None,
     r"layout_rng must be one of \('generator', 'safety_gymnasium'\), got 'RandomState'"),
    ({"layout_rng": "safety_gymnasium", "fixed_layout": True, "layout_seed": -1}, None,
     r"layout_seed must be an int in \[0, 2\*\*32\) with layout_rng='safety_gymnasium'.*got -1"),
    ({"layout_rng": "safety_gymnasium"}, 2**32,
     r"seed must be an int in \[0, 2\*\*32\).*got 4294967296"),
])
def test_bad_layout_rng_settings_are_rejected(kwargs, reset_seed, message):
    with pytest.raises(ValueError, match=message):
        SafeNavigationEnv("Point", "Goal", 1, **kwargs).reset(seed=reset_seed)


# ------------------------------------------------------------ the goal drawn again at reset
def _layout_then_goal(seed_rng, env):
    xy, _ = sample_layout(seed_rng, env._keepouts, env.task.extent)
    layout_goal = xy["goal"].copy()
    return layout_goal, first_goal(GeneratorDraws(seed_rng), xy, env._keepouts, env.task.extent)


@pytest.mark.parametrize("name", ["SafetyPointGoal1-v0", "SafetyCarPush2-v0"])
def test_a_reset_draws_the_goal_again_clear_of_every_object(name):
    env = SafeNavigationEnv(**NAVIGATION_TASKS[name])
    keep = env._keepouts
    for seed in range(4):
        env.reset(seed=seed)
        layout_goal, goal = _layout_then_goal(seeding.np_random(seed)[0], env)
        assert np.array_equal(env.object_xy("goal")[0], goal)
        assert not np.array_equal(goal, layout_goal)
        for other, xy in env.layout.items():
            if other != "goal":
                assert math.dist(goal, xy) >= keep["goal"] + keep[other], (seed, other)


def test_fixed_layout_keeps_the_goal_drawn_again_at_its_first_reset():
    env = SafeNavigationEnv("Point", "Goal", 2, fixed_layout=True, layout_seed=11)
    _, goal = _layout_then_goal(np.random.default_rng(11), env)
    for seed in (0, 1):
        env.reset(seed=seed)
        assert np.array_equal(env.object_xy("goal")[0], goal)
