"""Driving: COX-Q's SMARTS benchmark on three scenarios of our own (optional extra).

================================ ================ =============================================
``make_env`` id                  scenario         the conflict
================================ ================ =============================================
``SmartsOvertaking-v0``          ``overtaking``   pass a slow leader using the other lane,
                                                  through a stream of faster cars
``SmartsIntersection-v0``        ``intersection`` left turn at a 4-way junction across two
                                                  crossing streams and oncoming traffic
``SmartsTJunction-v0``           ``tjunction``    left turn from a side road across the main
                                                  road's two streams
================================ ================ =============================================

Contract (before :func:`~coxq_torchrl.envs.make_env`'s transforms): a float64 48-d
``"observation"`` (see :class:`~coxq_torchrl.envs.driving.env.SmartsDrivingEnv`), a 2-d action
in ``[-1, 1]``, the reward (route progress in m, +30 at the goal), a float64 scalar ``"cost"``
(10 on a collision, off-road, off-route or wrong-way event; the episode then ends, as in the
paper) and boolean flags ``"collision"``, ``"off_road"``, ``"off_route"``, ``"wrong_way"``,
``"reached_goal"`` and ``"timeout"`` shaped like ``"done"`` (``[..., 1]``). Episodes last at most
250 steps of 0.1 s; a timeout is ``truncated``, a goal or a cost event ``terminated``.

The tasks are always registered, so their names validate in configs; building one without the
extra raises an ``ImportError`` that says ``pip install 'coxq-torchrl[driving]'``. Task keyword
arguments (``make_env(name, **kwargs)``, the config's ``env.kwargs``) are those of
:class:`~coxq_torchrl.envs.driving.env.SmartsDrivingEnv`, e.g. ``traffic_rate``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from torchrl.envs import EnvBase

from coxq_torchrl.envs.cost_info import CostInfoReader
from coxq_torchrl.envs.driving.env import EVENT_FLAGS
from coxq_torchrl.envs.driving.scenarios import DRIVING_EXTRA, require_smarts
from coxq_torchrl.envs.registry import register_family

__all__ = [
    "DRIVING_TASKS",
    "DRIVING_EXTRA",
    "EPISODE_COST_LIMIT",
    "GAMMA",
    "HORIZON",
    "build_driving",
]

DRIVING_TASKS: dict[str, str] = {
    "SmartsOvertaking-v0": "overtaking",
    "SmartsIntersection-v0": "intersection",
    "SmartsTJunction-v0": "tjunction",
}
HORIZON = 250
# One cost event costs 10 and ends the episode, so D = 1 allows at most one unsafe episode in
# ten on average. This is our choice; preset=driving sets the authors' Q-scale limit d = 2.5.
EPISODE_COST_LIMIT = 1.0
GAMMA = 0.99
GYM_NAMESPACE = "coxq"


def build_driving(name: str, *, device: str = "cpu", **task_kwargs: Any) -> EnvBase:
    """One TorchRL env of a driving task (a ``GymWrapper`` over ``SmartsDrivingEnv``)."""
    require_smarts()
    from torchrl.envs import GymWrapper

    from coxq_torchrl.envs.driving.env import SmartsDrivingEnv

    task_kwargs.setdefault("max_episode_steps", HORIZON)
    env = GymWrapper(SmartsDrivingEnv(DRIVING_TASKS[name], **task_kwargs), device=device)
    # The cost (float64 scalar) and the event flags (bool, shaped like "done"), read strictly.
    return env.set_info_dict_reader(CostInfoReader(flags=EVENT_FLAGS))


def _accepted_kwargs(name: str) -> tuple[str, ...]:
    """``SmartsDrivingEnv``'s keyword parameters and the scenario's traffic parameters (its
    ``**traffic``). ``max_episode_steps`` is left out: the episode length is the registry's
    ``horizon`` (``env.horizon``), which the cost limit's scaling relies on."""
    import inspect

    from coxq_torchrl.envs.driving.env import SmartsDrivingEnv
    from coxq_torchrl.envs.driving.scenarios import SCENARIOS
    from coxq_torchrl.envs.registry import MAKE_ENV_ARGUMENTS

    params = inspect.signature(SmartsDrivingEnv).parameters.values()
    own = [p.name for p in params if p.kind is p.KEYWORD_ONLY]
    skip = {"max_episode_steps", *MAKE_ENV_ARGUMENTS}
    return tuple(n for n in own if n not in skip) + tuple(SCENARIOS[DRIVING_TASKS[name]].defaults)


def _register() -> None:
    # Not cheap_build: building one starts a SMARTS simulation (and needs the extra).
    register_family(
        "driving", DRIVING_TASKS, build_driving, episode_cost_limit=EPISODE_COST_LIMIT,
        horizon=HORIZON, gamma=GAMMA,
        accepted_kwargs=_accepted_kwargs,
    )
    for name, scenario in DRIVING_TASKS.items():
        env_id = f"{GYM_NAMESPACE}/{name}"
        if env_id not in gym.registry:
            # No gym TimeLimit: SMARTS ends the episode itself (the "timeout" flag).
            gym.register(
                id=env_id,
                entry_point="coxq_torchrl.envs.driving.env:SmartsDrivingEnv",
                kwargs={"scenario": scenario, "max_episode_steps": HORIZON},
            )


_register()
