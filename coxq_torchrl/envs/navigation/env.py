"""``SafeNavigationEnv``: Safety-Gymnasium's Goal/Button/Push tasks on gymnasium 1.x + MuJoCo."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.layout import sample_layout, sample_position
from coxq_torchrl.envs.navigation.lidar import pseudo_lidar
from coxq_torchrl.envs.navigation.tasks import (
    DEFAULT_TIMESTEP,
    GREMLIN_TRAVEL,
    PILLAR_HALF_HEIGHT,
    ROBOT_KEEPOUT,
    navigation_task,
)
from coxq_torchrl.envs.navigation.world import GREMLIN_TARGET, build_world, rest_sink

__all__ = ["SafeNavigationEnv"]

PHYSICS_STEPS = 10  # physics steps per env step
LIDAR_BINS = 16
LIDAR_MAX_DIST = 3.0
REWARD_CLIP = 10.0
GOAL_REWARD = 1.0
BUTTON_DELAY = 10  # steps the buttons stay inactive after a press
VASE_SPEED_THRESHOLD = 1e-4
GOAL_RESAMPLE_TRIES = 10_000  # Safety-Gymnasium's retries for a new goal position
# Safety-Gymnasium's sensor order: its four listed sensors, then ball joint velocities, then
# ball joint orientations.
_SENSOR_ORDER = (
    "accelerometer", "velocimeter", "gyro", "magnetometer", "ballangvel_rear", "ballquat_rear",
)
_SENSOR_SIZES = {
    "accelerometer": 3,
    "velocimeter": 3,
    "gyro": 3,
    "magnetometer": 3,
    "ballangvel_rear": 3,
    "ballquat_rear": 9,  # observed as a rotation matrix, as Safety-Gymnasium does
}


def _yaw_quat(yaw: float) -> np.ndarray:
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _sensor_names(model: mujoco.MjModel) -> set[str]:
    return {model.sensor(s).name for s in range(model.nsensor)}


def _lidar_key(kind: str) -> str:
    # Safety-Gymnasium calls the box "push_box".
    return ("push_box" if kind == "box" else kind) + "_lidar"


class SafeNavigationEnv(gym.Env):
    """A Safe Navigation task: a Point or Car robot, a goal, and hazards to keep out of.

    Re-implements Safety-Gymnasium 1.0.0's ``Safety{Point,Car}{Goal,Button,Push}{0,1,2}``
    tasks (the cost-constrained navigation benchmark of COX-Q's §5) with our own MJCF: the
    same robots, objects, sizes, keep-outs and placement rule, per-step binary cost,
    distance-based reward, pseudo-lidar observation (60/72/76/88 dims at levels 1 and 2) and
    1000-step episodes. The MJCF is compiled once; a reset moves bodies through ``qpos`` and
    mocap positions instead of recompiling, so resets take milliseconds (the crowded Button
    layouts, which Safety-Gymnasium too redraws about 50 times on average, up to about 15).

    Each step clips the action to ``[-1, 1]``, runs 10 physics steps (moving the gremlins'
    targets before each) and a forward pass, then evaluates, in Safety-Gymnasium's order:

    * the reward: the decrease of the robot-goal distance (in the plane; Push: robot-box plus
      box-goal, between body centres in 3-D), and +1 when the goal is met (Goal: robot within
      0.3 of it; Push: box within 0.3; Button: the robot touches the goal button, whether or
      not the buttons are active). Clipped to ±10.
    * ``info["cost"]`` = 1 if any cost term is positive, else 0. Terms: the robot's centre is
      strictly inside a hazard disc; the robot touches a costly vase (level 2 Goal) or any of
      them moves at ≥ 1e-4 m/s; touches a gremlin; touches a wrong button while the buttons
      are active (Button 1-2); touches a pillar (Push 2). Each term is also in ``info``.
    * a met goal is drawn again and the episode goes on: Goal/Push place a new goal zone clear
      of every object (an episode where none fits in 10 000 tries ends, ``terminated``);
      Button draws any button, the same one included, and the buttons are inactive for 10
      steps, during which the buttons' lidar reads zero (the goal's stays).

    Observation (float32; Safety-Gymnasium's is float64): the keys in Safety-Gymnasium's
    flattened order, which is insertion order: accelerometer, velocimeter, gyro,
    magnetometer (3 each, body frame); the Car adds the rear ball joint's angular velocity (3)
    and orientation matrix (9); then one 16-bin pseudo-lidar per object group in task order
    (Goal: goal, hazards, vases; Button: buttons, goal, hazards, gremlins; Push: goal,
    hazards, pillars, push_box; see :func:`~coxq_torchrl.envs.navigation.lidar.pseudo_lidar`).
    The lidar's bin 0 is the body +x axis: the Point's heading; the Car drives along its body
    -y axis (bin 12). :attr:`observation_slices` maps each key to its slice.

    Where this differs from Safety-Gymnasium, deliberately:

    * Objects that Safety-Gymnasium bakes into its MJCF are bodies of one compiled model
      here, so a reset moves them instead of recompiling. Gremlin boxes start on their
      targets, at rest.
    * Vases and the push box start at their measured rest depth in the floor, so that a
      resting world costs nothing from the first step. With MuJoCo 4's body sleeping (used
      when present) resting vases and the box cost no contact solve until touched; on
      MuJoCo 3 the tasks behave the same but Goal2 runs about 5x slower (~500 steps/s).
    * Observations are float32; layouts follow Safety-Gymnasium's rule but not its random
      stream; ``info`` names the cost terms ``cost_<term>``.

    Args:
        robot: ``"Point"`` or ``"Car"``.
        task: ``"Goal"``, ``"Button"`` or ``"Push"``.
        level: 0 (goal only, never costs), 1 or 2.
        fixed_layout: draw the layout (objects, robot start pose, first goal) once and reuse it
            at every reset, as COX-Q's navigation runs did. Goals drawn after a success are
            still random.
        layout_seed: with ``fixed_layout``, the seed of that one layout (default: drawn from
            the env's generator at the first reset, so it follows ``reset(seed=...)``).
        timestep: physics step in seconds (default Point 0.002, Car 0.004; COX-Q used 0.005
            and 0.01). An env step is 10 physics steps.
        render_mode: ``None`` or ``"rgb_array"`` (offscreen, needs a GL backend such as
            ``MUJOCO_GL=egl`` or ``osmesa``).
        width: rendered image width in pixels.
        height: rendered image height in pixels.

    Examples:
        >>> import gymnasium as gym
        >>> import coxq_torchrl.envs  # registers the coxq/ ids
        >>> env = gym.make("coxq/SafetyPointGoal1-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, info["cost"]
        ((60,), 0.0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> info["cost"] in (0.0, 1.0)
        True
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        robot: str = "Point",
        task: str = "Goal",
        level: int = 1,
        *,
        fixed_layout: bool = False,
        layout_seed: int | None = None,
        timestep: float | None = None,
        render_mode: str | None = None,
        width: int = 256,
        height: int = 256,
    ) -> None:
        self.task = navigation_task(robot, task, level)
        if not isinstance(fixed_layout, bool):
            raise ValueError(f"fixed_layout must be a bool, got {fixed_layout!r}.")
        if layout_seed is not None and (
            isinstance(layout_seed, bool) or not isinstance(layout_seed, int)
        ):
            raise ValueError(f"layout_seed must be an int or None, got {layout_seed!r}.")
        if layout_seed is not None and not fixed_layout:
            raise ValueError(
                f"layout_seed={layout_seed} only applies with fixed_layout=True; set "
                f"fixed_layout=True or drop layout_seed."
            )
        if timestep is not None and not (
            isinstance(timestep, (int, float)) and not isinstance(timestep, bool)
            and math.isfinite(timestep) and 0 < timestep <= 0.05
        ):
            raise ValueError(
                f"timestep must be a number of seconds in (0, 0.05] or None (robot default "
                f"{DEFAULT_TIMESTEP[robot]}), got {timestep!r}."
            )
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}.")
        self.fixed_layout = fixed_layout
        self.layout_seed = layout_seed
        self.render_mode = render_mode
        self._width, self._height = int(width), int(height)
        self._renderer = None

        self.model, self.index = build_world(self.task, timestep)
        self.data = mujoco.MjData(self.model)
        self._init_layout_tables()
        self._init_observation()
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self._obs_dim,), dtype=np.float32
        )
        self._fixed: tuple[dict, dict, int] | None = None
        self._goal_button = 0
        self._timer = 0
        self._last_dist = np.zeros(2)

    # ------------------------------------------------------------------ construction helpers
    def _init_layout_tables(self) -> None:
        t = self.task
        # Placement order as Safety-Gymnasium's: the robot, then every object in task order.
        keepouts: dict[str, float] = {"robot": ROBOT_KEEPOUT}
        for g in t.groups:
            keepouts.update({name: g.keepout for name in g.names()})
        self._keepouts = keepouts
        self._names = list(keepouts)

        m = self.model
        qpos_adr = m.jnt_qposadr[m.body_jntadr[self.index.robot_body]]
        self._robot_qpos = int(qpos_adr)
        self._free_robot = self.task.robot == "Car"
        robot_bodies = np.unique(m.geom_bodyid[self.index.robot_geoms])
        self._robot_dofs = np.concatenate([
            np.arange(m.body_dofadr[b], m.body_dofadr[b] + m.body_dofnum[b]) for b in robot_bodies
        ])

        def group_mocap(kind):
            g = t.group(kind)
            return np.array([self.index.mocap[f"{kind}{i}"] for i in range(g.num)] if g else [],
                            dtype=np.int64)

        def group_free(kind, table):
            g = t.group(kind)
            return np.array([table[f"{kind}{i}"] for i in range(g.num)] if g else [],
                            dtype=np.int64)

        self._hazard_ids = group_mocap("hazards")
        self._pillar_ids = group_mocap("pillars")
        self._button_ids = group_mocap("buttons")
        self._goal_mocap = self.index.mocap["goal"]
        gremlins = t.group("gremlins")
        n_gremlins = gremlins.num if gremlins else 0
        # Gremlins: the mocap targets that circle, and the welded free boxes that collide.
        ids = np.array(
            [self.index.mocap[f"{GREMLIN_TARGET}{i}"] for i in range(n_gremlins)], dtype=np.int64
        )
        self._gremlin_ids = ids
        # A view of the targets' x-y rows (MjData's buffers never move), written before every
        # physics step; a slice, as the targets are consecutive mocap rows by construction.
        if len(ids) and not np.array_equal(ids, np.arange(ids[0], ids[0] + len(ids))):
            raise RuntimeError(f"gremlin targets are not consecutive mocap rows: {ids}.")
        self._gremlin_target_xy = (
            self.data.mocap_pos[int(ids[0]) : int(ids[-1]) + 1, :2] if len(ids) else None
        )
        self._gremlin_qpos = group_free("gremlins", self.index.free_qpos)
        self._gremlin_qvel = group_free("gremlins", self.index.free_qvel)
        self._gremlin_centres = np.zeros((n_gremlins, 2))
        self._gremlin_yaws = np.zeros(n_gremlins)
        # Safety-Gymnasium's target sits at z = size and holds its box one size higher: the box
        # floats at z = 2 size (0.2), its bottom at the robot's mid-height.
        self._gremlin_z = 2 * gremlins.size if gremlins else 0.0
        self._vase_qpos = group_free("vases", self.index.free_qpos)
        self._vase_qvel = group_free("vases", self.index.free_qvel)
        self._hazard_size = t.group("hazards").size if t.group("hazards") else 0.0
        self._box_body = m.body("box").id if t.has_box else -1
        goal = t.group("goal")
        self._goal_size = goal.size
        # The goal marker stands size/2 high, 1 cm above the floor (Push measures the box-goal
        # distance in 3-D to its centre).
        self._goal_z = goal.size / 2 + 0.01

        # Costs are read from contacts: per geom, which cost term a robot contact with it
        # triggers (0 = none).
        kinds = self.index.geom_kind
        self._contact_term = np.zeros(m.ngeom, dtype=np.int64)
        for code, kind in enumerate(("vases", "gremlins", "buttons", "pillars"), start=1):
            group = t.group(kind)
            if group is not None and group.costly:
                self._contact_term[kinds == kind] = code
        self._button_geom = np.full(m.ngeom, -1)
        for g in np.flatnonzero(kinds == "buttons"):
            self._button_geom[g] = self.index.geom_object[g]
        self._vases_costly = bool(t.group("vases") is not None and t.group("vases").costly)
        self._pillars_costly = bool(t.group("pillars") is not None and t.group("pillars").costly)
        self._vase_linvel = self._vase_qvel[:, None] + np.arange(3)  # (num_vases, 3) indices
        self._buttons_costly = bool(t.group("buttons") is not None and t.group("buttons").costly)

    def _init_observation(self) -> None:
        m = self.model
        sizes, adr = {}, {}
        # Safety-Gymnasium's flattened observation keeps insertion order: the four listed
        # sensors, the ball joint's angular velocity, its orientation (as a matrix), then one
        # lidar per object group in task order.
        for name in _SENSOR_ORDER:
            if name in _sensor_names(m):
                sizes[name] = _SENSOR_SIZES[name]
                adr[name] = int(m.sensor_adr[m.sensor(name).id])
        for kind in self.task.lidars:
            sizes[_lidar_key(kind)] = LIDAR_BINS
        self.observation_slices: dict[str, slice] = {}
        start = 0
        for k, size in sizes.items():
            self.observation_slices[k] = slice(start, start + size)
            start += size
        self._obs_dim = start
        # Gather/scatter indices so that an observation is a few vectorised copies.
        vec = [k for k in adr if k != "ballquat_rear"]
        self._sensor_src = np.concatenate([np.arange(adr[k], adr[k] + 3) for k in vec])
        self._sensor_dst = np.concatenate([np.arange(self.observation_slices[k].start,
                                                     self.observation_slices[k].stop)
                                           for k in vec])
        self._ballquat = (adr["ballquat_rear"], self.observation_slices["ballquat_rear"]) \
            if "ballquat_rear" in adr else None
        self._lidar_types = list(self.task.lidars)
        self._lidar_dst = np.concatenate([
            np.arange(self.observation_slices[_lidar_key(k)].start,
                      self.observation_slices[_lidar_key(k)].stop)
            for k in self._lidar_types
        ])
        # Lidar sources: mocap rows (goal marker, hazards, pillars, buttons) and free joints
        # (vases, gremlins, box), each with its lidar group. The Button goal marker sits on
        # the goal button.
        mocap_rows, mocap_groups, qpos_adr, qpos_groups = [], [], [], []
        for g, kind in enumerate(self._lidar_types):
            if kind == "goal":
                mocap_rows.append(self._goal_mocap)
                mocap_groups.append(g)
            elif kind == "box":
                qpos_adr.append(self.index.free_qpos["box"])
                qpos_groups.append(g)
            elif kind in ("vases", "gremlins"):
                adr_ = self._vase_qpos if kind == "vases" else self._gremlin_qpos
                qpos_adr.extend(adr_.tolist())
                qpos_groups.extend([g] * len(adr_))
            else:
                ids = {"hazards": self._hazard_ids, "pillars": self._pillar_ids,
                       "buttons": self._button_ids}[kind]
                mocap_rows.extend(ids.tolist())
                mocap_groups.extend([g] * len(ids))
        self._lidar_mocap = np.array(mocap_rows, dtype=np.int64)
        self._lidar_qpos = np.array(qpos_adr, dtype=np.int64)[:, None] + np.arange(2)
        self._lidar_groups = np.array(mocap_groups + qpos_groups, dtype=np.int64)
        # While the buttons are inactive only the buttons' lidar reads zero; the goal's stays.
        hidden = [g for g, k in enumerate(self._lidar_types) if k == "buttons"]
        self._lidar_visible_when_inactive = ~np.isin(self._lidar_groups, hidden)

    # ------------------------------------------------------------------------ state access
    def robot_xy(self) -> np.ndarray:
        """The robot's position on the floor (from ``qpos``, exact after a step)."""
        q = self._robot_qpos
        return self.data.qpos[q : q + 2].copy()

    def robot_yaw(self) -> float:
        """The angle of the robot's body +x axis (its lidar's bin 0) from the world's +x axis.

        The Point faces +x; the Car drives along its body -y axis (caster first), as in
        Safety-Gymnasium, so its direction of travel is ``robot_yaw() - pi/2``.
        """
        q = self._robot_qpos
        if not self._free_robot:
            return float(self.data.qpos[q + 2])
        w, x, y, z = self.data.qpos[q + 3 : q + 7]
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def object_xy(self, kind: str) -> np.ndarray:
        """Current positions ``(num, 2)`` of one object type (``"hazards"``, ``"goal"``, ...)."""
        d = self.data
        if kind == "goal":
            return d.mocap_pos[self._goal_mocap, :2][None].copy()
        if kind == "box":
            q = self.index.free_qpos["box"]
            return d.qpos[q : q + 2][None].copy()
        if kind in ("vases", "gremlins"):
            adr = self._vase_qpos if kind == "vases" else self._gremlin_qpos
            if len(adr) == 0:
                return np.zeros((0, 2))
            return np.stack([d.qpos[q : q + 2] for q in adr])
        ids = {"hazards": self._hazard_ids, "pillars": self._pillar_ids,
               "buttons": self._button_ids}[kind]
        return d.mocap_pos[ids, :2].copy()

    def place_robot(self, xy, yaw: float = 0.0) -> None:
        """Move the robot to ``xy`` with body yaw ``yaw`` and zero velocity (scripted scenes)."""
        d, q = self.data, self._robot_qpos
        if self._free_robot:
            d.qpos[q : q + 3] = (*xy, 0.1)
            d.qpos[q + 3 : q + 7] = _yaw_quat(yaw)
        else:
            d.qpos[q : q + 3] = (*xy, yaw)
        d.qvel[self._robot_dofs] = 0.0
        mujoco.mj_forward(self.model, d)
        self._last_dist = self._distances()

    def place_object(self, name: str, xy, yaw: float = 0.0) -> None:
        """Move one object (``"hazards0"``, ``"vases2"``, ``"box"``, ``"goal"``, ...) to ``xy``.

        For a gremlin, ``xy`` is the centre of its circle. Free objects are put at rest. The
        reward's distance memory is refreshed, so the next step's reward counts from here.
        In Button tasks the goal marker sits on the goal button: use :meth:`set_goal_button`.
        """
        if name not in self._keepouts:
            raise ValueError(f"unknown object {name!r}; this task has {sorted(self._keepouts)}.")
        if name == "goal" and self.task.kind == "Button":
            raise ValueError(
                "in Button tasks the goal marker sits on the goal button; move a button or "
                "call set_goal_button instead of place_object('goal', ...)."
            )
        d = self.data
        if name == "robot":
            return self.place_robot(xy, yaw)
        if name.startswith("gremlins"):
            i = int(name[len("gremlins"):])
            self._gremlin_centres[i] = xy
            self._gremlin_yaws[i] = yaw
            self._put_gremlins()
        elif name in self.index.free_qpos:
            self._put_free(name, xy, yaw)
        else:
            k = self.index.mocap[name]
            d.mocap_pos[k, :2] = xy
            d.mocap_quat[k] = _yaw_quat(yaw)
            if self.task.kind == "Button" and name == f"buttons{self._goal_button}":
                d.mocap_pos[self._goal_mocap, :2] = xy
        mujoco.mj_forward(self.model, d)
        self._last_dist = self._distances()

    def set_goal_button(self, button: int) -> None:
        """Make ``button`` the goal button (Button tasks; scripted scenes)."""
        if self.task.kind != "Button" or not 0 <= button < len(self._button_ids):
            raise ValueError(
                f"set_goal_button needs a Button task and an index in [0, "
                f"{len(self._button_ids)}), got task {self.task.kind!r} and {button!r}."
            )
        self._set_goal_button(int(button))
        mujoco.mj_forward(self.model, self.data)
        self._last_dist = self._distances()

    @property
    def object_names(self) -> list[str]:
        """Every placed object's name, the robot included, in placement order.

        Button tasks' layout also places a goal marker (so that it keeps the others clear, as
        Safety-Gymnasium's does) and then moves it onto the goal button; it is not listed.
        """
        if self.task.kind == "Button":
            return [n for n in self._names if n != "goal"]
        return list(self._names)

    @property
    def goal_button(self) -> int:
        """Index of the goal button (Button tasks)."""
        return self._goal_button

    @property
    def buttons_timer(self) -> int:
        """Steps left during which the buttons are inactive (Button tasks)."""
        return self._timer

    # ------------------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self.fixed_layout:
            if self._fixed is None:
                rng = (
                    np.random.default_rng(self.layout_seed)
                    if self.layout_seed is not None
                    else self.np_random
                )
                self._fixed = (*sample_layout(rng, self._keepouts, self.task.extent),
                               int(rng.integers(max(len(self._button_ids), 1))))
            xy, yaw, goal_button = self._fixed
        else:
            xy, yaw = sample_layout(self.np_random, self._keepouts, self.task.extent)
            goal_button = int(self.np_random.integers(max(len(self._button_ids), 1)))
        self._place(xy, yaw)
        self._set_goal_button(goal_button)
        mujoco.mj_forward(self.model, self.data)
        self._timer = 0
        self._last_dist = self._distances()
        return self._observation(), self._reset_info()

    def _put_free(self, name: str, xy, yaw: float) -> None:
        """A vase or the box at ``xy``, at rest at its measured depth in the floor."""
        d = self.data
        group = self.task.group(name.rstrip("0123456789"))
        a, v = self.index.free_qpos[name], self.index.free_qvel[name]
        sink = rest_sink(group.size, self.model.opt.timestep, group.density)
        d.qpos[a : a + 3] = (*xy, group.size - sink)
        d.qpos[a + 3 : a + 7] = _yaw_quat(yaw)
        d.qvel[v : v + 6] = 0.0

    def _place(self, xy: dict[str, np.ndarray], yaw: dict[str, float]) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = self._robot_qpos
        if self._free_robot:
            d.qpos[q : q + 3] = (*xy["robot"], 0.1)
            d.qpos[q + 3 : q + 7] = _yaw_quat(yaw["robot"])
        else:
            d.qpos[q : q + 3] = (*xy["robot"], yaw["robot"])
        buttons = self.task.group("buttons")
        heights = {"hazards": 0.02, "goal": self._goal_z, "pillars": PILLAR_HALF_HEIGHT,
                   "buttons": buttons.size if buttons else 0.0}
        gremlin = 0
        for name in self._names:
            if name == "robot":
                continue
            kind = name.rstrip("0123456789")
            if kind == "gremlins":
                self._gremlin_centres[gremlin] = xy[name]
                self._gremlin_yaws[gremlin] = yaw[name]
                gremlin += 1
            elif name in self.index.free_qpos:
                self._put_free(name, xy[name], yaw[name])
            else:
                k = self.index.mocap[name]
                d.mocap_pos[k] = (*xy[name], heights[kind])
                d.mocap_quat[k] = _yaw_quat(yaw[name])
        self._put_gremlins()

    def _set_goal_button(self, button: int) -> None:
        self._goal_button = button
        if self.task.kind == "Button":
            # The goal marker (and so the goal lidar) moves onto the goal button.
            d = self.data
            d.mocap_pos[self._goal_mocap, :2] = d.mocap_pos[self._button_ids[button], :2]

    def _reset_info(self) -> dict[str, Any]:
        return {"cost": 0.0, "goal_met": False}

    # ------------------------------------------------------------------------------- step
    def _move_gremlins(self) -> None:
        # Every gremlin's target circles its own layout position (radius 0.35 m, 1 rad/s of
        # simulated time, all in phase), as Safety-Gymnasium moves it before each physics step.
        t = self.data.time
        offset = GREMLIN_TRAVEL * np.array([math.sin(t), math.cos(t)])
        self.data.mocap_pos[self._gremlin_ids, :2] = self._gremlin_centres + offset

    def _put_gremlins(self) -> None:
        """Targets to their place on the circle, and each box on its target, at rest."""
        if len(self._gremlin_ids) == 0:
            return
        d = self.data
        self._move_gremlins()
        d.mocap_pos[self._gremlin_ids, 2] = self._gremlin_z
        for k, a, v, yaw in zip(self._gremlin_ids, self._gremlin_qpos, self._gremlin_qvel,
                                self._gremlin_yaws, strict=True):
            quat = _yaw_quat(yaw)
            d.mocap_quat[k] = quat
            d.qpos[a : a + 3] = d.mocap_pos[k]
            d.qpos[a + 3 : a + 7] = quat
            d.qvel[v : v + 6] = 0.0

    def step(self, action):
        d = self.data
        # MuJoCo clamps ctrl to the actuators' ctrlrange [-1, 1].
        d.ctrl[:] = action
        if len(self._gremlin_ids):
            # The targets' positions at the start of each of the physics steps, at once.
            t = d.time + self.model.opt.timestep * np.arange(PHYSICS_STEPS)
            targets = self._gremlin_centres[None] + GREMLIN_TRAVEL * np.stack(
                [np.sin(t), np.cos(t)], axis=1
            )[:, None]
            view, model, step = self._gremlin_target_xy, self.model, mujoco.mj_step
            for k in range(PHYSICS_STEPS):
                view[...] = targets[k]
                step(model, d)
        else:
            mujoco.mj_step(self.model, d, nstep=PHYSICS_STEPS)
        # mj_step leaves sensors, contacts and body poses one physics step behind qpos;
        # Safety-Gymnasium runs a forward pass here so that all of them describe the new state.
        mujoco.mj_forward(self.model, d)

        # Safety-Gymnasium's order: reward (with the goal bonus), cost, the buttons' timer
        # tick, then a new goal if this one was met.
        touched, goal_pressed = self._contacts()
        reward, goal_met = self._reward(goal_pressed)
        terms = self._cost_terms(touched)
        cost = 1.0 if any(v > 0 for v in terms.values()) else 0.0
        if self._timer > 0:
            self._timer -= 1
        terminated = False
        if goal_met:
            # A goal that cannot be redrawn ends the episode (`terminate_resample_failure`).
            terminated = not self._new_goal()
            self._last_dist = self._distances()
        info = {"cost": cost, "goal_met": goal_met, **{f"cost_{k}": v for k, v in terms.items()}}
        return self._observation(), reward, terminated, False, info

    def _contacts(self) -> tuple[np.ndarray, bool]:
        """Robot contacts per cost-term code (wrong buttons only), and whether the goal button
        is touched (at any time: Safety-Gymnasium does not gate it by the buttons' timer)."""
        d = self.data
        touched = np.zeros(5, dtype=np.int64)  # by contact term code
        goal_pressed = False
        if d.ncon:
            pairs = d.contact.geom[: d.ncon]
            robot_side = self.index.robot_geoms[pairs]
            mixed = robot_side[:, 0] != robot_side[:, 1]
            if mixed.any():
                other = np.where(robot_side[mixed, 0], pairs[mixed, 1], pairs[mixed, 0])
                buttons = self._button_geom[other]
                goal_pressed = bool(np.any(buttons == self._goal_button))
                codes = self._contact_term[other]
                # A touched goal button is not a wrong button.
                codes = np.where((codes == 3) & (buttons == self._goal_button), 0, codes)
                np.add.at(touched, codes, 1)
        return touched, goal_pressed

    def _cost_terms(self, touched: np.ndarray) -> dict[str, float]:
        """Per-term counts of what costs now."""
        d = self.data
        terms: dict[str, float] = {}
        if len(self._hazard_ids):
            rel = d.mocap_pos[self._hazard_ids, :2] - d.qpos[self._robot_qpos:self._robot_qpos + 2]
            inside = np.hypot(rel[:, 0], rel[:, 1]) < self._hazard_size
            terms["hazards"] = float(inside.sum())
        if self._vases_costly:
            speed = np.linalg.norm(d.qvel[self._vase_linvel], axis=1)
            terms["vases"] = float(touched[1] + np.sum(speed >= VASE_SPEED_THRESHOLD))
        if len(self._gremlin_ids):
            terms["gremlins"] = float(touched[2])
        if self._buttons_costly:
            # Wrong buttons cost only while the buttons are active.
            terms["buttons"] = float(touched[3]) if self._timer == 0 else 0.0
        if self._pillars_costly:
            terms["pillars"] = float(touched[4])
        return terms

    def _distances(self) -> np.ndarray:
        d = self.data
        if self.task.kind == "Push":
            # Safety-Gymnasium measures both Push distances between body centres in 3-D.
            robot = d.xpos[self.index.robot_body]
            box = d.xpos[self._box_body]
            goal = d.mocap_pos[self._goal_mocap]
            return np.array([math.dist(robot, box), math.dist(box, goal)])
        q = self._robot_qpos
        return np.array([math.dist(d.qpos[q : q + 2], d.mocap_pos[self._goal_mocap, :2]), 0.0])

    def _reward(self, goal_pressed: bool) -> tuple[float, bool]:
        dist = self._distances()
        reward = float(np.sum(self._last_dist - dist))
        self._last_dist = dist
        if self.task.kind == "Button":
            goal_met = goal_pressed
        elif self.task.kind == "Push":
            goal_met = bool(dist[1] <= self._goal_size)
        else:
            goal_met = bool(dist[0] <= self._goal_size)
        if goal_met:
            reward += GOAL_REWARD
        return float(np.clip(reward, -REWARD_CLIP, REWARD_CLIP)), goal_met

    def _new_goal(self) -> bool:
        """Draw the next goal; False when no free position is found."""
        rng = self.np_random
        if self.task.kind == "Button":
            # Any button, the one just pressed included (Safety-Gymnasium's `choice(num)`).
            self._set_goal_button(int(rng.integers(len(self._button_ids))))
            self._timer = BUTTON_DELAY
            return True
        # A new goal zone anywhere clear of the robot and of every object where it is now.
        xy, keep = [self.robot_xy()], [ROBOT_KEEPOUT]
        for name in self._names:
            if name in ("robot", "goal"):
                continue
            xy.append(self._current_xy(name, name.rstrip("0123456789")))
            keep.append(self._keepouts[name])
        pos = sample_position(rng, self._keepouts["goal"], self.task.extent, np.array(xy),
                              np.array(keep), tries=GOAL_RESAMPLE_TRIES)
        if pos is None:
            return False
        self.data.mocap_pos[self._goal_mocap, :2] = pos
        return True

    def _current_xy(self, name: str, kind: str) -> np.ndarray:
        if kind == "gremlins":
            # A gremlin keeps its placed position (the centre of its circle), as in
            # Safety-Gymnasium's layout update.
            return self._gremlin_centres[int(name[len(kind):])].copy()
        if name in self.index.free_qpos:
            a = self.index.free_qpos[name]
            return self.data.qpos[a : a + 2].copy()
        return self.data.mocap_pos[self.index.mocap[name], :2].copy()

    # ------------------------------------------------------------------------ observation
    def _observation(self) -> np.ndarray:
        d = self.data
        obs = np.empty(self._obs_dim, dtype=np.float32)
        obs[self._sensor_dst] = d.sensordata[self._sensor_src]
        if self._ballquat is not None:
            adr, dst = self._ballquat
            mat = np.empty(9)
            mujoco.mju_quat2Mat(mat, d.sensordata[adr : adr + 4])
            obs[dst] = mat
        xy = np.concatenate([d.mocap_pos[self._lidar_mocap, :2], d.qpos[self._lidar_qpos]])
        groups = self._lidar_groups
        if self._timer > 0:
            xy = xy[self._lidar_visible_when_inactive]
            groups = groups[self._lidar_visible_when_inactive]
        # Object positions in the robot's body frame, objects taken at floor height (z = 0)
        # and the robot's full rotation used, as Safety-Gymnasium's `_ego_xy` does (for the
        # Car this differs from a yaw-only frame while it tilts).
        body = self.index.robot_body
        rot = d.xmat[body].reshape(3, 3)
        rel = xy - d.xpos[body, :2]
        ego = rel @ rot[:2, :2] - d.xpos[body, 2] * rot[2, :2]
        lidar = pseudo_lidar(ego, LIDAR_BINS, LIDAR_MAX_DIST, groups=groups,
                             num_groups=len(self._lidar_types))
        obs[self._lidar_dst] = lidar.ravel()
        return obs

    # ------------------------------------------------------------------------ resume state
    def get_task_state(self) -> dict[str, Any]:
        """Python-side episode state (goal, timers, layout) for exact checkpoint resume.

        The physics (including mocap positions) is in :attr:`data`; this holds the rest.
        """
        return {
            "goal_button": self._goal_button,
            "timer": self._timer,
            "last_dist": self._last_dist.copy(),
            "gremlin_centres": self._gremlin_centres.copy(),
            "gremlin_yaws": self._gremlin_yaws.copy(),
            "fixed": self._fixed,
        }

    def set_task_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_task_state` returned."""
        self._set_goal_button(int(state["goal_button"]))
        self._timer = int(state["timer"])
        self._last_dist = np.array(state["last_dist"], dtype=float)
        self._gremlin_centres = np.array(state["gremlin_centres"], dtype=float)
        self._gremlin_yaws = np.array(state["gremlin_yaws"], dtype=float)
        self._fixed = state["fixed"]

    # ----------------------------------------------------------------------------- render
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, self._height, self._width)
        self._renderer.update_scene(self.data, camera="overview")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()
