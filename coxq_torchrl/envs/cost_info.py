"""Reading the cost that gymnasium-style environments put in their ``info`` dict."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.gym_like import BaseInfoDictReader

from coxq_torchrl.transforms.cost_signal import missing_cost_error

__all__ = ["CostInfoReader", "gym_cost_env"]


class CostInfoReader(BaseInfoDictReader):
    """Copy ``info[key]`` into the step/reset output as a float64 scalar observation.

    TorchRL's ``default_info_dict_reader`` fills a missing entry with zeros once its spec is
    known, which for a cost would silently claim safety. This reader raises instead, on reset
    and on every step, so an environment that forgets the cost cannot be trained on. The
    entry's form (float64, no trailing dim) matches TorchRL's ``SafetyGymnasiumEnv``, so one
    :class:`~coxq_torchrl.transforms.CostSignal` downstream serves both sources.

    Args:
        key: the info entry holding the per-step cost. Defaults to ``"cost"``.

    Examples:
        >>> import gymnasium as gym
        >>> from torchrl.envs import GymWrapper
        >>> import coxq_torchrl.envs  # registers the coxq/ ids
        >>> env = GymWrapper(gym.make("coxq/SafetySwimmerVelocity-v1"))
        >>> env = env.set_info_dict_reader(CostInfoReader())
        >>> env.rand_step(env.reset())["next", "cost"].dtype
        torch.float64
    """

    def __init__(self, key: str = "cost") -> None:
        self.key = key
        self._spec = Composite({key: Unbounded(shape=(), dtype=torch.float64)}, shape=())

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        if self.key not in info_dict:
            raise missing_cost_error(self.key, f"the env's info dict (keys: {sorted(info_dict)})")
        tensordict.set(self.key, torch.as_tensor(info_dict[self.key], dtype=torch.float64))
        return tensordict

    @property
    def info_spec(self) -> Composite:
        return self._spec


def gym_cost_env(gym_id: str, *, device: str | torch.device = "cpu", **kwargs: Any):
    """``gymnasium.make(gym_id, **kwargs)`` as a TorchRL env whose info cost is read strictly.

    The builder of every gymnasium-backed task family (velocity, navigation).
    """
    import gymnasium as gym
    from torchrl.envs import GymWrapper

    env = GymWrapper(gym.make(gym_id, **kwargs), device=device)
    return env.set_info_dict_reader(CostInfoReader())
