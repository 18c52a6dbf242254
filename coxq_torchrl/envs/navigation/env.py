"""``SafeNavigationEnv``: Safety-Gymnasium's Goal/Button/Push tasks on gymnasium 1.x + MuJoCo."""

from __future__ import annotations

import logging
import math
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.costs import CostTerms
from coxq_torchrl.envs.navigation.kinds import task_kind
from coxq_torchrl.envs.navigation.layout import (
    GeneratorDraws,
    LayoutDraws,
    SafetyGymnasiumDraws,
)
from coxq_torchrl.envs.navigation.objects import FREE_KINDS, ObjectTable
from coxq_torchrl.envs.navigation.observation import Observer
from coxq_torchrl.envs.navigation.tasks import (
    DEFAULT_TIMESTEP,
    OBJECT_KINDS,
    ROBOT_ID,
    navigation_task,
)
from coxq_torchrl.envs.navigation.world import build_world

__all__ = ["LAYOUT_RNGS", "SafeNavigationEnv"]

logger = logging.getLogger(__name__)

PHYSICS_STEPS = 10  # physics steps per env step
REWARD_CLIP = 10.0
GOAL_REWARD = 1.0
REWARD_EXCEPTION = -10.0  # Safety-Gymnasium's reward for a step whose physics failed
LAYOUT_RNGS = ("generator", "safety_gymnasium")
_RANDOM_STATE_SEEDS = 2**32  # np.random.RandomState takes seeds in [0, 2**32)
# MuJoCo's divergence warnings: it resets mjData (the whole world) when one fires in a step.
_DIVERGENCE_WARNINGS = np.array([int(mujoco.mjtWarning.mjWARN_BADQPOS),
                                 int(mujoco.mjtWarning.mjWARN_BADQVEL),
                                 int(mujoco.mjtWarning.mjWARN_BADQACC)])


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

    A step whose physics fails (MuJoCo raises ``mujoco.FatalError``, or its divergence check
    finds a NaN or huge value in ``qpos``/``qvel``/``qacc`` and resets the world) ends the
    episode as Safety-Gymnasium's ``MujocoException`` branch does: ``truncated``, reward
    -10, ``info["cost"] = info["cost_exception"] = 1``, no goal processing. It returns the
    observation from before the step (the world's state is lost) and logs a warning; the
    env must then be reset (another step raises a ``RuntimeError``).

    A reset draws the layout (robot pose and every object, by rejection sampling with
    Safety-Gymnasium's keep-outs; the goal zone is placed too, so that the others keep clear
    of it) and then, as Safety-Gymnasium's reset does, draws the episode's goal again: Goal
    and Push put the goal zone anywhere clear of every other object; Button picks the goal
    button.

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
    * Observations are float32; ``info`` names the cost terms ``cost_<term>``. Layouts follow
      Safety-Gymnasium's rule; its random stream too with ``layout_rng="safety_gymnasium"``.

    Args:
        robot: ``"Point"`` or ``"Car"``.
        task: ``"Goal"``, ``"Button"`` or ``"Push"``.
        level: 0 (goal only, never costs), 1 or 2.
        fixed_layout: draw the layout (objects, robot start pose, first goal, the goal drawn
            again as at every reset) once and reuse it at every reset, as COX-Q's navigation
            runs did and as Safety-Gymnasium's ``randomize_layout=False`` does. Goals drawn
            after a success are still random.
        layout_seed: with ``fixed_layout``, the seed of that one layout (default: drawn from
            the env's generator at the first reset, so it follows ``reset(seed=...)``).
        layout_rng: where the layouts' and goals' random draws come from.

            * ``"generator"`` (default): the env's ``np_random`` (``np.random.Generator``),
              with vectorised rejection sampling; same rule and distribution as
              Safety-Gymnasium, not its numbers.
            * ``"safety_gymnasium"``: Safety-Gymnasium 1.0.0's own stream, a
              ``np.random.RandomState`` drawn in its order (see
              :class:`~coxq_torchrl.envs.navigation.layout.SafetyGymnasiumDraws`), so that
              ``reset(seed=s)`` gives the layout, start yaw and first goal that
              Safety-Gymnasium's ``env.reset(seed=s)`` gives: numbers can be compared seed
              for seed. ``reset()`` without a seed goes on with the stream, as there; the
              stream also advances once per step and at each goal drawn after a success, so
              the next episode's layout still matches while the episodes before it drew the
              same numbers (the same number of steps, no goal met), but in general not once
              a goal was met (where the robot or box meets it is our physics'). Seeds must be in
              ``[0, 2**32)``; without any seed the stream is seeded from ``np_random``. With
              ``fixed_layout`` the stream is seeded with ``layout_seed`` (default: the first
              reset's seed) and rewound to just after the layout's draws at every reset, as
              Safety-Gymnasium re-seeds it with a constant at every reset. Draws are one
              number at a time, as there: a Button reset takes about 0.15 s on average (up
              to about 0.5 s), 10x the default's; Goal and Push resets take milliseconds.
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
        layout_rng: str = "generator",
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
        if layout_rng not in LAYOUT_RNGS:
            raise ValueError(f"layout_rng must be one of {LAYOUT_RNGS}, got {layout_rng!r}.")
        if layout_rng == "safety_gymnasium" and layout_seed is not None:
            _check_random_state_seed("layout_seed", layout_seed)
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
        self.layout_rng = layout_rng
        self.render_mode = render_mode
        self._width, self._height = int(width), int(height)
        self._renderer = None

        self.model, self.index = build_world(self.task, timestep)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._robot_qpos = int(m.jnt_qposadr[m.body_jntadr[self.index.robot_body]])
        robot_bodies = np.unique(m.geom_bodyid[self.index.robot_geoms])
        self._robot_dofs = np.concatenate([
            np.arange(m.body_dofadr[b], m.body_dofadr[b] + m.body_dofnum[b]) for b in robot_bodies
        ])
        self._objects = ObjectTable(self.task, m, self.index, self.data, self._robot_qpos)
        self._gremlins = self._objects.gremlins
        self._kind = task_kind(self._objects)
        self._costs = CostTerms(self.task, m, self.index, self._robot_qpos)
        self._observer = Observer(self.task, m, self.index, self._objects)
        self.observation_slices: dict[str, slice] = self._observer.slices
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(self._observer.dim,), dtype=np.float32
        )
        self._fixed: tuple[dict, dict, int] | None = None
        # Safety-Gymnasium's stream (layout_rng="safety_gymnasium"), and with fixed_layout
        # its state just after the layout's draws, restored at every reset.
        self._sg: SafetyGymnasiumDraws | None = None
        self._sg_fixed_state: tuple | None = None
        self._layout: dict[str, np.ndarray] = {}
        self._last_dist = np.zeros(2)
        self._last_obs: np.ndarray | None = None
        self._failed = False  # the last step's physics failed: the world needs a reset

    @property
    def _keepouts(self) -> dict[str, float]:
        # Placement keep-outs by object name, in placement order (the layout sampler's input).
        return self._objects.keepouts

    # ------------------------------------------------------------------------ state access
    def robot_xy(self) -> np.ndarray:
        """The robot's position on the floor (from ``qpos``, exact after a step)."""
        return self._objects.robot_xy()

    def robot_yaw(self) -> float:
        """The angle of the robot's body +x axis (its lidar's bin 0) from the world's +x axis.

        The Point faces +x; the Car drives along its body -y axis (caster first), as in
        Safety-Gymnasium, so its direction of travel is ``robot_yaw() - pi/2``.
        """
        q = self._robot_qpos
        if not self._objects.free_robot:
            return float(self.data.qpos[q + 2])
        w, x, y, z = self.data.qpos[q + 3 : q + 7]
        return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))

    def object_xy(self, kind: str) -> np.ndarray:
        """Current positions ``(num, 2)`` of one object type (``"hazards"``, ``"goal"``, ...).

        A gremlin's is its box's, which the weld pulls along its circle.
        """
        if kind not in OBJECT_KINDS:
            raise ValueError(f"kind must be one of {OBJECT_KINDS}, got {kind!r}.")
        d = self.data
        rows = self._objects.group_rows(kind)
        if kind in FREE_KINDS:
            if len(rows) == 0:
                return np.zeros((0, 2))
            return np.stack([d.qpos[q : q + 2] for q in rows])
        return d.mocap_pos[rows, :2].copy()

    def place_robot(self, xy, yaw: float = 0.0) -> None:
        """Move the robot to ``xy`` with body yaw ``yaw`` and zero velocity (scripted scenes)."""
        self._objects.put_robot(xy, yaw)
        self.data.qvel[self._robot_dofs] = 0.0
        self._refresh()

    def place_object(self, name: str, xy, yaw: float = 0.0) -> None:
        """Move one object (``"hazards0"``, ``"vases2"``, ``"box"``, ``"goal"``, ...) to ``xy``.

        For a gremlin, ``xy`` is the centre of its circle. Free objects are put at rest. The
        reward's distance memory is refreshed, so the next step's reward counts from here.
        In Button tasks the goal marker sits on the goal button: use :meth:`set_goal_button`.
        """
        oid = self._objects.by_name.get(name)
        if oid is None:
            raise ValueError(f"unknown object {name!r}; this task has {sorted(self._keepouts)}.")
        self._kind.check_movable(oid)
        if oid == ROBOT_ID:
            return self.place_robot(xy, yaw)
        self._objects.move(oid, xy, yaw)
        self._kind.moved(oid)
        self._refresh()

    def set_goal_button(self, button: int) -> None:
        """Make ``button`` the goal button (Button tasks; scripted scenes)."""
        self._kind.check_goal_button(button)
        self._kind.set_goal_button(int(button))
        self._refresh()

    def _refresh(self) -> None:
        # After a scripted move: derived quantities, the reward's distance memory and the
        # observation a failed step would fall back on describe the new scene.
        mujoco.mj_forward(self.model, self.data)
        self._last_dist = self._kind.distances()
        self._last_obs = self._observer(self.data, self._kind.timer > 0)

    @property
    def object_names(self) -> list[str]:
        """Every placed object's name, the robot included, in placement order.

        Button tasks' layout also places a goal marker (so that it keeps the others clear, as
        Safety-Gymnasium's does) and then moves it onto the goal button; it is not listed.
        """
        return [o.name for o in self._kind.listed(self._objects.ids)]

    @property
    def goal_button(self) -> int:
        """Index of the goal button (Button tasks)."""
        return self._kind.goal_button

    @property
    def buttons_timer(self) -> int:
        """Steps left during which the buttons are inactive (Button tasks)."""
        return self._kind.timer

    def _current_xy(self, name: str, kind: str) -> np.ndarray:
        # Where the object ``name`` (of type ``kind``) is now, as a new goal keeps clear of it.
        oid = self._objects.by_name[name]
        if oid.kind != kind:
            raise ValueError(f"object {name!r} is of type {oid.kind!r}, not {kind!r}.")
        return self._objects.xy(oid)

    @property
    def layout(self) -> dict[str, np.ndarray]:
        """The positions drawn at the last reset, by object name, the robot's included.

        The goal's is the episode's first goal (Goal, Push), drawn again after the layout; in
        Button tasks it is where the goal marker was placed before it moved onto the goal
        button (the others keep clear of it), as in Safety-Gymnasium's ``world_info.layout``.
        A gremlin's is the centre of its circle.
        """
        return {name: xy.copy() for name, xy in self._layout.items()}

    # ------------------------------------------------------------------------------ reset
    def _draws(self) -> LayoutDraws:
        # The source of the goals drawn during an episode.
        return self._sg if self._sg is not None else GeneratorDraws(self.np_random)

    def _draw_world(self, draws: LayoutDraws) -> tuple[dict, dict, int]:
        xy, yaw = draws.layout(self._keepouts, self.task.extent)
        goal_button = self._kind.draw_first_goal(draws, xy)
        return xy, yaw, goal_button

    def _reset_safety_gymnasium(self, seed: int | None) -> tuple[dict, dict, int]:
        # Safety-Gymnasium seeds a RandomState at reset(seed=s) and otherwise goes on with it.
        def stream(s: int | None) -> SafetyGymnasiumDraws:
            if s is None:
                s = int(self.np_random.integers(_RANDOM_STATE_SEEDS))
            return SafetyGymnasiumDraws(np.random.RandomState(s))

        if not self.fixed_layout:
            if seed is not None or self._sg is None:
                self._sg = stream(seed)
            return self._draw_world(self._sg)
        if self._fixed is None:
            self._sg = stream(self.layout_seed if self.layout_seed is not None else seed)
            self._fixed = self._draw_world(self._sg)
            self._sg_fixed_state = self._sg.rs.get_state()
        else:
            self._sg.rs.set_state(self._sg_fixed_state)
        return self._fixed

    def _reset_generator(self) -> tuple[dict, dict, int]:
        if not self.fixed_layout:
            return self._draw_world(GeneratorDraws(self.np_random))
        if self._fixed is None:
            rng = (np.random.default_rng(self.layout_seed) if self.layout_seed is not None
                   else self.np_random)
            self._fixed = self._draw_world(GeneratorDraws(rng))
        return self._fixed

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        sg = self.layout_rng == "safety_gymnasium"
        if sg and seed is not None:
            _check_random_state_seed("seed", seed)
        super().reset(seed=seed)
        xy, yaw, goal_button = self._reset_safety_gymnasium(seed) if sg else self._reset_generator()
        self._layout = {name: np.array(v, dtype=float) for name, v in xy.items()}
        self._objects.place_all(xy, yaw)
        self._kind.set_goal_button(goal_button)
        mujoco.mj_forward(self.model, self.data)
        self._kind.timer = 0
        self._last_dist = self._kind.distances()
        self._failed = False
        self._last_obs = self._observer(self.data, False)
        return self._last_obs.copy(), {"cost": 0.0, "goal_met": False}

    # ------------------------------------------------------------------------------- step
    def _physics(self, action) -> None:
        d = self.data
        # MuJoCo clamps ctrl to the actuators' ctrlrange [-1, 1].
        d.ctrl[:] = action
        gremlins = self._gremlins
        if gremlins.num:
            # The targets' positions at the start of each of the physics steps, at once.
            targets = gremlins.targets(d.time + self.model.opt.timestep * np.arange(PHYSICS_STEPS))
            view, model, step = gremlins.target_xy, self.model, mujoco.mj_step
            for k in range(PHYSICS_STEPS):
                view[...] = targets[k]
                step(model, d)
        else:
            mujoco.mj_step(self.model, d, nstep=PHYSICS_STEPS)
        # mj_step leaves sensors, contacts and body poses one physics step behind qpos;
        # Safety-Gymnasium runs a forward pass here so that all of them describe the new state.
        mujoco.mj_forward(self.model, d)

    def _physics_failed(self, why: str):
        # Safety-Gymnasium's MujocoException branch: truncate with its exception reward and a
        # cost of 1, skipping the reward, cost and goal processing. Its observation would
        # describe a broken (NaN, or reset) world, so the last good one is returned.
        logger.warning("%s: physics failed during a step (%s); the episode is truncated.",
                       self.task.name, why)
        self._failed = True
        info = {"cost": 1.0, "goal_met": False, "cost_exception": 1.0}
        if self._last_obs is None:  # stepped before any reset: there is no earlier state
            self._last_obs = np.full(self.observation_space.shape, np.nan, dtype=np.float32)
        return self._last_obs.copy(), REWARD_EXCEPTION, False, True, info

    def step(self, action):
        if self._failed:
            raise RuntimeError(
                f"{self.task.name}: the last step's physics failed and truncated the episode; "
                f"call reset() before stepping again."
            )
        d = self.data
        self._draws().physics_step()
        try:
            self._physics(action)
        except mujoco.FatalError as err:
            return self._physics_failed(f"mujoco.FatalError: {err}")
        bad = d.warning.number[_DIVERGENCE_WARNINGS]
        if bad.any():
            # MuJoCo found a NaN/huge value and reset mjData: every object left its place.
            names = [str(mujoco.mjtWarning(int(w))).split(".")[-1]
                     for w, n in zip(_DIVERGENCE_WARNINGS, bad, strict=True) if n]
            return self._physics_failed(f"MuJoCo divergence warning {', '.join(names)}")

        # Safety-Gymnasium's order: reward (with the goal bonus), cost, the buttons' timer
        # tick, then a new goal if this one was met.
        kind = self._kind
        touched, goal_pressed = self._costs.contacts(d, kind.goal_button)
        dist = kind.distances()
        reward = float(np.sum(self._last_dist - dist))
        self._last_dist = dist
        goal_met = kind.goal_met(dist, goal_pressed)
        if goal_met:
            reward += GOAL_REWARD
        reward = float(np.clip(reward, -REWARD_CLIP, REWARD_CLIP))
        terms = self._costs.terms(d, touched, buttons_active=kind.timer == 0)
        cost = 1.0 if any(v > 0 for v in terms.values()) else 0.0
        kind.tick()
        terminated = False
        if goal_met:
            # A goal that cannot be redrawn ends the episode (`terminate_resample_failure`).
            terminated = not kind.new_goal(self._draws())
            self._last_dist = kind.distances()
        info = {"cost": cost, "goal_met": goal_met, **{f"cost_{k}": v for k, v in terms.items()}}
        self._last_obs = self._observer(d, kind.timer > 0)
        return self._last_obs.copy(), reward, terminated, False, info

    # ------------------------------------------------------------------------ resume state
    def get_task_state(self) -> dict[str, Any]:
        """Python-side episode state (goal, timers, layout) for exact checkpoint resume.

        The physics (including mocap positions) is in :attr:`data`; this holds the rest.
        """
        return {
            "goal_button": self._kind.goal_button,
            "timer": self._kind.timer,
            "last_dist": self._last_dist.copy(),
            "gremlin_centres": self._gremlins.centres.copy(),
            "gremlin_yaws": self._gremlins.yaws.copy(),
            "fixed": self._fixed,
            "layout": self.layout,
            "failed": self._failed,
            "safety_gymnasium_stream": self._sg.rs.get_state() if self._sg is not None else None,
            "safety_gymnasium_fixed_state": self._sg_fixed_state,
        }

    def set_task_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`get_task_state` returned."""
        self._kind.set_goal_button(int(state["goal_button"]))
        self._kind.timer = int(state["timer"])
        self._last_dist = np.array(state["last_dist"], dtype=float)
        self._gremlins.centres = np.array(state["gremlin_centres"], dtype=float)
        self._gremlins.yaws = np.array(state["gremlin_yaws"], dtype=float)
        self._fixed = state["fixed"]
        self._layout = {k: np.array(v, dtype=float) for k, v in state["layout"].items()}
        self._failed = bool(state["failed"])
        stream = state["safety_gymnasium_stream"]
        if stream is None:
            self._sg = None
        else:
            self._sg = SafetyGymnasiumDraws(np.random.RandomState())
            self._sg.rs.set_state(stream)
        self._sg_fixed_state = state["safety_gymnasium_fixed_state"]
        # The physics (restored before this call) gives the observation of the saved step.
        self._last_obs = self._observer(self.data, self._kind.timer > 0)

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


def _check_random_state_seed(name: str, seed: object) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not (
        0 <= seed < _RANDOM_STATE_SEEDS
    ):
        raise ValueError(
            f"{name} must be an int in [0, 2**32) with layout_rng='safety_gymnasium' "
            f"(np.random.RandomState's seeds), got {seed!r}."
        )
