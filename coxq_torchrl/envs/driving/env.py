"""``SmartsDrivingEnv``: one ego car in a SMARTS scenario as a single-agent gymnasium env.

SMARTS's own ``SingleAgent`` wrapper does not work on gymnasium 1.x, so
this is our adapter over ``HiWayEnvV1`` (``RelativeTargetPose`` actions, unformatted
observations), with the observation, action, reward and cost of the COX-Q driving benchmark.
SMARTS is imported when an env is built, never at module import, so the package imports
without the optional extra.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from coxq_torchrl.envs.driving.features import (
    NEIGHBOUR_RADIUS,
    OBS_DIM,
    WAYPOINT_AHEAD,
    forward,
    observation_vector,
)
from coxq_torchrl.envs.driving.scenarios import (
    SCENARIOS,
    build_scenario,
    require_smarts,
    traffic_params,
)

__all__ = [
    "AGENT_ID",
    "EVENT_FLAGS",
    "OBS_DIM",
    "SmartsDrivingEnv",
    "action_to_relative_pose",
]

AGENT_ID = "ego"
# Flags written to the info dict at every step (and read into the TensorDict).
EVENT_FLAGS = ("collision", "off_road", "off_route", "wrong_way", "reached_goal", "timeout")

MAX_SPEED = 20.0  # m/s at action[0] = 1 (the road's limit is 13.89)
MAX_TURN = 0.2  # rad of heading change per step at |action[1]| = 1
STEP_SEC = 0.1  # SMARTS step; RelativeTargetPose targets are reached within one step


def action_to_relative_pose(action: Any, heading: float) -> np.ndarray:
    """Our 2-D action in ``[-1, 1]^2`` as SMARTS's ``RelativeTargetPose`` ``(dx, dy, dheading)``.

    ``action[0]`` sets the speed, ``(a0 + 1) / 2 * MAX_SPEED`` (``-1`` stands still; no
    reverse); ``action[1]`` the heading change ``a1 * MAX_TURN`` (positive turns left). The
    car moves ``speed * STEP_SEC`` metres along the mean of its old and new heading, in world
    coordinates (SMARTS's pose box is ±1e10 in the world frame). Out-of-range actions are
    clipped.

    Examples:
        >>> action_to_relative_pose([1.0, 0.0], heading=0.0)  # full speed, facing north
        array([0., 2., 0.])
        >>> action_to_relative_pose([-1.0, 0.5], heading=0.0)  # turn on the spot
        array([0. , 0. , 0.1])
    """
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0)
    distance = (a[0] + 1.0) / 2.0 * MAX_SPEED * STEP_SEC
    dh = a[1] * MAX_TURN
    dx, dy = distance * forward(heading + dh / 2.0)
    return np.array([dx, dy, dh]) + 0.0  # + 0.0 turns -0.0 into 0.0


def _quiet_smarts_loggers() -> None:
    # SMARTS logs every simulation step ("SMARTS") and every sensor reset ("SensorManager") at
    # INFO, which floods any application logging at INFO (hydra's default). Raise them to
    # WARNING unless the application has set their level itself.
    import logging

    for name in ("SMARTS", "SensorManager"):
        logger = logging.getLogger(name)
        if logger.level == logging.NOTSET:
            logger.setLevel(logging.WARNING)


def _reap_sumo_zombies() -> None:
    # SMARTS kills its SUMO process and drops the handle without waiting for it, which leaves
    # a zombie entry until this process exits; collect the exit status of those.
    import psutil

    for child in psutil.Process().children():
        try:
            if child.status() == psutil.STATUS_ZOMBIE and "sumo" in child.name():
                child.wait(timeout=0)
        except (psutil.Error, ChildProcessError):
            pass


class SmartsDrivingEnv(gym.Env):
    """One ego car in one of the driving scenarios (COX-Q's third benchmark family).

    Observation (float32, ``OBS_DIM = 48``), all in the ego frame (x forward, y left): ego
    speed, yaw rate, lateral offset and heading error to the route; 8 route waypoints ahead;
    the mission goal and its distance; the 5 nearest other vehicles within 50 m. Its blocks
    are named in :data:`~coxq_torchrl.envs.driving.features.OBSERVATION_SLICES` (see
    :mod:`~coxq_torchrl.envs.driving.features`).

    Action: ``[-1, 1]^2``, speed and heading change (:func:`action_to_relative_pose`).

    Per step: ``reward`` = distance driven along the route (SMARTS's trip meter, m) + 30 when the
    goal is reached; ``info["cost"]`` = 10.0 on a collision, off-road, off-route or wrong-way
    event, else 0.0 (any of these ends the episode, as in the paper); info flags
    ``collision``, ``off_road``, ``off_route``, ``wrong_way``, ``reached_goal`` and ``timeout``
    (:data:`EVENT_FLAGS`). ``terminated`` on a cost event or the goal; ``truncated`` (with
    ``timeout``) when ``max_episode_steps`` run out first. SMARTS sets both of its done flags
    at any end, so the timeout comes from our own step count (and its
    ``reached_max_episode_steps`` event).

    Each env runs its own SUMO process (on a free port) and pybullet; :meth:`close` ends them.
    SUMO's per-reset logs go to ``log_dir`` (a temporary folder removed at :meth:`close` when
    ``None``), never to ``~/.smarts``.

    Args:
        scenario: ``"overtaking"``, ``"intersection"`` or ``"tjunction"``.
        max_episode_steps: episode length T (steps of 0.1 s); the paper's is 250.
        goal_bonus: reward added when the goal is reached.
        cost_value: cost of a terminal safety event.
        log_dir: where SUMO writes its logs; ``None`` = a temporary folder.
        cache_dir: root of the built-scenario cache (see
            :func:`~coxq_torchrl.envs.driving.scenarios.scenario_dir`).
        seed: seeds SMARTS (and through it SUMO's seed at each reset).
        **traffic: the scenario's traffic parameters (``traffic_rate`` vehicles/hour per
            stream; ``leader_speed`` m/s for overtaking).

    Raises:
        ImportError: SMARTS is not installed (names the extra ``coxq-torchrl[driving]``).
        ValueError: an unknown scenario or a parameter out of range.

    Examples:
        >>> env = SmartsDrivingEnv("tjunction")  # doctest: +SKIP
        >>> obs, info = env.reset(seed=0)  # doctest: +SKIP
        >>> obs.shape, info["cost"]  # doctest: +SKIP
        ((48,), 0.0)
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        scenario: str,
        *,
        max_episode_steps: int = 250,
        goal_bonus: float = 30.0,
        cost_value: float = 10.0,
        log_dir: str | Path | None = None,
        cache_dir: str | Path | None = None,
        seed: int | None = None,
        **traffic: Any,
    ) -> None:
        if scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {scenario!r}.")
        if (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, int)
            or max_episode_steps < 1
        ):
            raise ValueError(
                f"max_episode_steps must be an integer >= 1, got {max_episode_steps!r}."
            )
        for key, value in (("goal_bonus", goal_bonus), ("cost_value", cost_value)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise ValueError(f"{key} must be a number >= 0, got {value!r}.")
        params = traffic_params(scenario, **traffic)
        require_smarts()
        _quiet_smarts_loggers()
        from smarts.core.agent_interface import (
            AgentInterface,
            DoneCriteria,
            NeighborhoodVehicles,
            Waypoints,
        )
        from smarts.core.controllers import ActionSpaceType
        from smarts.core.scenario import Scenario
        from smarts.env.gymnasium.hiway_env_v1 import HiWayEnvV1

        self.scenario_name = scenario
        self.max_episode_steps = max_episode_steps
        self.goal_bonus = float(goal_bonus)
        self.cost_value = float(cost_value)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

        root = build_scenario(scenario, params, cache_dir)
        self._own_log_dir = log_dir is None
        self.log_dir = (
            Path(tempfile.mkdtemp(prefix="coxq-smarts-")) if log_dir is None else Path(log_dir)
        )
        self.log_dir.mkdir(parents=True, exist_ok=True)
        interface = AgentInterface(
            action=ActionSpaceType.RelativeTargetPose,
            # SMARTS counts the reset as a completed step, so its limit of n ends an episode
            # after n - 1 actions; we count the actions ourselves and give it one more.
            max_episode_steps=max_episode_steps + 1,
            done_criteria=DoneCriteria(
                collision=True, off_road=True, off_route=True, wrong_way=True, not_moving=False
            ),
            neighborhood_vehicle_states=NeighborhoodVehicles(radius=NEIGHBOUR_RADIUS),
            waypoint_paths=Waypoints(lookahead=max(WAYPOINT_AHEAD) + 2),
        )
        # One scenario object, built here with our log folder: HiWayEnvV1's own scenario
        # iterator would log SUMO into ~/.smarts at every reset.
        # SMARTS 2.0.1 returns one mission per briefed agent (a list, not a dict).
        missions = {AGENT_ID: Scenario.discover_agent_missions(str(root), [AGENT_ID])[0]}
        traffic_specs = (Scenario.discover_traffic(str(root)) or [[]])[0]
        self._scenario = Scenario(
            str(root), traffic_specs=traffic_specs, missions=missions, log_dir=str(self.log_dir)
        )
        self._env = HiWayEnvV1(
            scenarios=[str(root)],
            agent_interfaces={AGENT_ID: interface},
            headless=True,
            seed=42 if seed is None else int(seed),
            observation_options="unformatted",
            environment_return_mode="per_agent",
        )
        self._last_obs = None
        self._closed = False

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            from smarts.core import seed as smarts_seed

            # SMARTS draws SUMO's seed from Python's `random` at every reset.
            smarts_seed(int(seed))
        observations, _ = self._env.reset(options={"scenario": self._scenario})
        self._last_obs = observations[AGENT_ID]
        self._steps = 0
        info = {"cost": 0.0, **{flag: False for flag in EVENT_FLAGS}}
        return observation_vector(self._last_obs), info

    def step(self, action):
        if self._last_obs is None:
            raise RuntimeError("call reset() before step().")
        heading = float(self._last_obs.ego_vehicle_state.heading)
        pose = action_to_relative_pose(action, heading)
        observations, rewards, dones, _, _ = self._env.step({AGENT_ID: pose})
        obs = observations[AGENT_ID]
        self._last_obs = obs
        self._steps += 1
        ev = obs.events
        flags = {
            "collision": len(ev.collisions) > 0,
            "off_road": bool(ev.off_road),
            "off_route": bool(ev.off_route),
            "wrong_way": bool(ev.wrong_way),
            "reached_goal": bool(ev.reached_goal),
        }
        unsafe = flags["collision"] or flags["off_road"] or flags["off_route"] or flags["wrong_way"]
        terminated = unsafe or flags["reached_goal"]
        out_of_time = self._steps >= self.max_episode_steps or bool(ev.reached_max_episode_steps)
        flags["timeout"] = out_of_time and not terminated
        reward = float(rewards[AGENT_ID]) + (self.goal_bonus if flags["reached_goal"] else 0.0)
        info = {"cost": self.cost_value if unsafe else 0.0, **flags}
        if bool(dones[AGENT_ID]) and not (terminated or flags["timeout"]):
            # SMARTS ended the episode for a reason we do not model: treat it as truncation.
            flags["timeout"] = True
            info["timeout"] = True
        if terminated or flags["timeout"]:
            self._last_obs = None
        return observation_vector(obs), reward, terminated, flags["timeout"], info

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._env.close()
        _reap_sumo_zombies()
        if self._own_log_dir:
            shutil.rmtree(self.log_dir, ignore_errors=True)
