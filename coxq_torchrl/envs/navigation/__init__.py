"""Safe Navigation: Safety-Gymnasium's Point/Car x Goal/Button/Push tasks, rebuilt on MuJoCo 3/4.

Safety-Gymnasium's navigation suite does not install next to gymnasium 1.x or on Python 3.11.
This package re-implements its 18 tasks, ``Safety{Point,Car}{Goal,Button,Push}{0,1,2}-v0``, as
Safety-Gymnasium 1.0.0 builds them (robots, objects, keep-outs, rules), with our own MJCF:
:class:`SafeNavigationEnv` is a gymnasium env (also registered as ``coxq/<name>``, 1000-step
``TimeLimit``) and every task is in :func:`~coxq_torchrl.envs.make_env`. The cost limit
registered for the family is COX-Q's D = 10 (OmniSafe's tables use 25: set
``env.episode_cost_limit`` in the config).

Layout: ``assets/`` (robot MJCF), ``tasks.py`` (the task table and ``(kind, index)`` object
ids), ``world.py`` (one compiled model per task), ``layout.py`` (rejection sampling),
``objects.py`` (placing and reading objects), ``kinds.py`` (the Goal/Button/Push rules),
``costs.py`` (cost terms), ``observation.py`` and ``lidar.py`` (the observation), ``env.py``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from torchrl.envs import EnvBase

from coxq_torchrl.envs.cost_info import gym_cost_env
from coxq_torchrl.envs.navigation.env import SafeNavigationEnv
from coxq_torchrl.envs.navigation.layout import LayoutError
from coxq_torchrl.envs.navigation.lidar import pseudo_lidar
from coxq_torchrl.envs.navigation.tasks import LEVELS, ROBOTS, TASK_KINDS, task_name

__all__ = [
    "NAVIGATION_TASKS",
    "LayoutError",
    "SafeNavigationEnv",
    "build_navigation",
    "pseudo_lidar",
]

GYM_NAMESPACE = "coxq"
HORIZON = 1000
EPISODE_COST_LIMIT = 10.0
GAMMA = 0.99  # Safety-Gymnasium's; preset=navigation sets COX-Q's 0.975

NAVIGATION_TASKS: dict[str, dict[str, Any]] = {
    task_name(robot, kind, level): {"robot": robot, "task": kind, "level": level}
    for robot in ROBOTS
    for kind in TASK_KINDS
    for level in LEVELS
}


def build_navigation(name: str, *, device: str = "cpu", **task_kwargs: Any) -> EnvBase:
    """One TorchRL env of a navigation task, emitting the cost as a ``"cost"`` entry."""
    return gym_cost_env(f"{GYM_NAMESPACE}/{name}", device=device, **task_kwargs)


def _register() -> None:
    from coxq_torchrl.envs.registry import register_family

    for name, kwargs in NAVIGATION_TASKS.items():
        env_id = f"{GYM_NAMESPACE}/{name}"
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point=SafeNavigationEnv,
                max_episode_steps=HORIZON,
                kwargs=kwargs,
            )
    from coxq_torchrl.envs.registry import gym_keyword_names

    register_family(
        "navigation", NAVIGATION_TASKS, build_navigation, episode_cost_limit=EPISODE_COST_LIMIT,
        horizon=HORIZON, gamma=GAMMA,
        accepted_kwargs=lambda name: gym_keyword_names(f"{GYM_NAMESPACE}/{name}"),
        cheap_build=True,
    )


_register()
