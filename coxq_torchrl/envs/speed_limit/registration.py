"""Registers the ``SpeedLimit*-v0`` tasks with :func:`~coxq_torchrl.envs.make_env`."""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial
from typing import Any

import torch

from coxq_torchrl.envs.registry import TaskInfo, keyword_names, register_task
from coxq_torchrl.envs.speed_limit.base import (
    SPEED_LIMIT_EPISODE_COST_LIMIT,
    SPEED_LIMIT_GAMMA,
    SPEED_LIMIT_HORIZON,
    SpeedLimitEnv,
)
from coxq_torchrl.envs.speed_limit.chain import SpeedLimitChainEnv
from coxq_torchrl.envs.speed_limit.line import SpeedLimit1DEnv
from coxq_torchrl.envs.speed_limit.planar import SpeedLimit2DEnv

_CLASSES = {
    "SpeedLimit1D-v0": SpeedLimit1DEnv,
    "SpeedLimit2D-v0": SpeedLimit2DEnv,
    "SpeedLimitChain-v0": SpeedLimitChainEnv,
}


def _build(
    name: str,
    *,
    device: str | torch.device = "cpu",
    batch_size: Sequence[int] = (),
    **task_kwargs: Any,
) -> SpeedLimitEnv:
    return _CLASSES[name](batch_size=batch_size, device=device, **task_kwargs)


for _name in _CLASSES:
    register_task(
        TaskInfo(
            name=_name,
            family="speed_limit",
            build=partial(_build, _name),
            episode_cost_limit=SPEED_LIMIT_EPISODE_COST_LIMIT,
            horizon=SPEED_LIMIT_HORIZON,
            gamma=SPEED_LIMIT_GAMMA,
            native_batch=True,
            accepted_kwargs=partial(keyword_names, _CLASSES[_name]),
            cheap_build=True,
        )
    )
