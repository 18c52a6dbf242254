"""Safe task families as TorchRL envs with one contract (docs/ALGORITHM.md, "Data contract").

Importing this package registers every task with :func:`make_env`, and the velocity,
navigation and driving tasks as gymnasium ids ``coxq/<name>``.
"""

from coxq_torchrl.envs import (
    dmc_velocity,  # noqa: F401  (registers the dm-control tasks)
    driving,  # noqa: F401  (registers the SMARTS driving tasks; SMARTS itself is optional)
    navigation,  # noqa: F401  (registers the Safe Navigation tasks)
    speed_limit,  # noqa: F401  (registers the SpeedLimit*-v0 tasks)
    toy_hazard,  # noqa: F401  (registers ToyHazard-v0)
    velocity,  # noqa: F401  (registers the Safe Velocity tasks)
)
from coxq_torchrl.envs.cost_info import CostInfoReader
from coxq_torchrl.envs.make import check_task_kwargs, make_env, safe_env_transforms
from coxq_torchrl.envs.navigation import SafeNavigationEnv
from coxq_torchrl.envs.registry import TaskInfo, available_envs, get_task, register_task
from coxq_torchrl.envs.safety_gymnasium import adapt_safety_gymnasium
from coxq_torchrl.envs.speed_limit import (
    SpeedLimit1DEnv,
    SpeedLimit2DEnv,
    SpeedLimitChainEnv,
    SpeedLimitEnv,
)
from coxq_torchrl.envs.toy_hazard import ToyHazardEnv

__all__ = [
    "CostInfoReader",
    "SafeNavigationEnv",
    "SpeedLimit1DEnv",
    "SpeedLimit2DEnv",
    "SpeedLimitChainEnv",
    "SpeedLimitEnv",
    "TaskInfo",
    "ToyHazardEnv",
    "adapt_safety_gymnasium",
    "available_envs",
    "get_task",
    "make_env",
    "check_task_kwargs",
    "register_task",
    "safe_env_transforms",
]
