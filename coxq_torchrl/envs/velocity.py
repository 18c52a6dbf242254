"""Safe Velocity: Safety-Gymnasium's velocity tasks on gymnasium 1.x's MuJoCo ``*-v4`` envs.

Safety-Gymnasium's ``Safety<Robot>Velocity-v1`` tasks are gymnasium's v4 locomotion envs with one
addition, a per-step cost ``1[speed > threshold]`` (docs/ALGORITHM.md, "Benchmark families"). We
build the v4 env from gymnasium's own registration (same class, same default kwargs, so physics,
observations, rewards and seeding are those of ``gymnasium.make("<Robot>-v4")``) and add the cost in
a wrapper. The v4 classes are instantiated directly rather than through
``gymnasium.make("<Robot>-v4")``: that call is what emits gymnasium's "v4 is out of date"
deprecation warning, once per env, and the v4 physics is exactly what this benchmark needs.

The Ant is Safety-Gymnasium's ``AntEnv()`` with its defaults: no contact forces in the
observation (27 dims), healthy torso height in [0.2, 1.0], ``ant.xml`` unchanged (gymnasium
0.28.1 and 1.x ship the same file and the same v4 code). Its random-action episode lengths
still differ from a Safety-Gymnasium install because that pins MuJoCo 2.3.3: the Ant's contact
dynamics diverge between MuJoCo versions within 20 steps, and random-action episodes (ended
mostly by the torso jumping above 1.0) last 18 to 1000 steps, so a 10-episode mean varies by
about ±90 steps. Over 500 episodes the means agree within their errors (172.5 ± 12.8 steps on
MuJoCo 4.0.1, 190.9 ± 13.6 on 2.3.3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import gymnasium as gym
from gymnasium.envs.registration import load_env_creator
from torchrl.envs import EnvBase

from coxq_torchrl.envs.cost_info import gym_cost_env

__all__ = [
    "VELOCITY_TASKS",
    "VelocityCost",
    "VelocityTask",
    "build_velocity",
    "make_velocity_gym_env",
]

GYM_NAMESPACE = "coxq"


@dataclass(frozen=True)
class VelocityTask:
    """Constants of one velocity task (thresholds are Safety-Gymnasium's)."""

    name: str
    base_id: str
    threshold: float
    speed: Literal["x", "planar"]
    base_kwargs: dict[str, Any] = field(default_factory=dict)


VELOCITY_TASKS: dict[str, VelocityTask] = {
    t.name: t
    for t in (
        VelocityTask("SafetyHalfCheetahVelocity-v1", "HalfCheetah-v4", 3.2096, "x"),
        VelocityTask("SafetyHopperVelocity-v1", "Hopper-v4", 0.7402, "x"),
        VelocityTask("SafetyWalker2dVelocity-v1", "Walker2d-v4", 2.3415, "x"),
        # Safety-Gymnasium's Ant observes no contact forces (27-dim obs).
        VelocityTask(
            "SafetyAntVelocity-v1", "Ant-v4", 2.6222, "planar", {"use_contact_forces": False}
        ),
        # Humanoid-v4 reports the mass centre's velocity as x/y_velocity.
        VelocityTask("SafetyHumanoidVelocity-v1", "Humanoid-v4", 1.4149, "planar"),
        VelocityTask("SafetySwimmerVelocity-v1", "Swimmer-v4", 0.2282, "x"),
    )
}

HORIZON = 1000
EPISODE_COST_LIMIT = 25.0
GAMMA = 0.99


class VelocityCost(gym.Wrapper):
    """Add ``info["cost"] = 1.0 if speed > threshold else 0.0`` to a v4 locomotion env.

    The speed is the one the v4 env already reports in its info: ``x_velocity`` (signed, so fast
    backward motion costs nothing) or the planar norm of ``(x_velocity, y_velocity)``. The
    comparison is strict. ``reset`` reports cost 0: the world starts cost-free.

    Args:
        env: a gymnasium MuJoCo v4 env whose info has ``x_velocity`` (and ``y_velocity``).
        threshold: the speed above which a step costs 1.
        speed: ``"x"`` or ``"planar"``.

    Examples:
        >>> import gymnasium as gym
        >>> import coxq_torchrl.envs  # registers the coxq/ ids
        >>> env = gym.make("coxq/SafetyHopperVelocity-v1")
        >>> _ = env.reset(seed=0)
        >>> info = env.step(env.action_space.sample())[-1]
        >>> info["cost"] in (0.0, 1.0)
        True
    """

    def __init__(self, env: gym.Env, threshold: float, speed: Literal["x", "planar"]) -> None:
        if speed not in ("x", "planar"):
            raise ValueError(f"speed must be 'x' or 'planar', got {speed!r}.")
        if not threshold > 0:
            raise ValueError(f"threshold must be > 0, got {threshold!r}.")
        super().__init__(env)
        self.threshold = float(threshold)
        self.speed = speed

    def speed_of(self, info: dict[str, Any]) -> float:
        """The task's speed read from a v4 step info."""
        if self.speed == "x":
            return float(info["x_velocity"])
        return math.hypot(float(info["x_velocity"]), float(info["y_velocity"]))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        info["cost"] = 0.0
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["cost"] = 1.0 if self.speed_of(info) > self.threshold else 0.0
        return obs, reward, terminated, truncated, info


def make_velocity_gym_env(task: str, **kwargs: Any) -> VelocityCost:
    """Gymnasium entry point of the ``coxq/Safety*Velocity-v1`` ids (TimeLimit added by gym)."""
    spec = VELOCITY_TASKS[task]
    base_spec = gym.spec(spec.base_id)
    creator = load_env_creator(base_spec.entry_point)
    env = creator(**{**base_spec.kwargs, **spec.base_kwargs, **kwargs})
    return VelocityCost(env, spec.threshold, spec.speed)


def register_gym_ids() -> None:
    """Register every velocity task as ``coxq/<name>`` in gymnasium (idempotent)."""
    for name in VELOCITY_TASKS:
        env_id = f"{GYM_NAMESPACE}/{name}"
        if env_id in gym.registry:
            continue
        gym.register(
            id=env_id,
            entry_point=make_velocity_gym_env,
            max_episode_steps=HORIZON,
            kwargs={"task": name},
        )


def build_velocity(name: str, *, device: str = "cpu", **task_kwargs: Any) -> EnvBase:
    """One TorchRL env of a velocity task, emitting the cost as a float64 ``"cost"`` entry."""
    return gym_cost_env(f"{GYM_NAMESPACE}/{name}", device=device, **task_kwargs)


def _register() -> None:
    from coxq_torchrl.envs.registry import register_family

    register_gym_ids()
    register_family(
        "velocity", VELOCITY_TASKS, build_velocity, episode_cost_limit=EPISODE_COST_LIMIT,
        horizon=HORIZON, gamma=GAMMA,
        # The MuJoCo v4 constructors pass **kwargs on to MujocoEnv: the names cannot be
        # listed, so building one copy (about 30 ms) is the check.
        accepted_kwargs=None,
        cheap_build=True,
    )


_register()
