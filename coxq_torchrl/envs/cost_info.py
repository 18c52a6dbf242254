"""Reading the cost that gymnasium-style environments put in their ``info`` dict."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs.gym_like import BaseInfoDictReader

from coxq_torchrl.errors import missing_cost_error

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
        flags: info entries read as boolean event flags of shape ``(1,)`` (shaped like
            ``"done"``), e.g. the driving tasks' ``"collision"``. They are read as strictly as
            the cost: a missing flag raises a ``KeyError`` (a flag read as ``False`` would
            hide a collision). Defaults to none.

    Examples:
        >>> import gymnasium as gym
        >>> from torchrl.envs import GymWrapper
        >>> import coxq_torchrl.envs  # registers the coxq/ ids
        >>> env = GymWrapper(gym.make("coxq/SafetySwimmerVelocity-v1"))
        >>> env = env.set_info_dict_reader(CostInfoReader())
        >>> env.rand_step(env.reset())["next", "cost"].dtype
        torch.float64
        >>> from tensordict import TensorDict
        >>> reader = CostInfoReader(flags=("collision",))
        >>> td = reader({"cost": 10.0, "collision": True}, TensorDict())
        >>> td["cost"].item(), td["collision"].tolist()
        (10.0, [True])
    """

    def __init__(self, key: str = "cost", *, flags: Sequence[str] = ()) -> None:
        if isinstance(flags, str) or not all(isinstance(f, str) for f in flags):
            raise ValueError(f"flags must be a sequence of info keys (str), got {flags!r}.")
        if key in flags:
            raise ValueError(f"flags must not include the cost key {key!r}, got {flags!r}.")
        self.key = key
        self.flags = tuple(flags)
        specs = {key: Unbounded(shape=(), dtype=torch.float64)}
        specs.update({flag: Binary(n=1, shape=(1,), dtype=torch.bool) for flag in self.flags})
        self._spec = Composite(specs, shape=())

    def __call__(self, info_dict: dict[str, Any], tensordict: TensorDictBase) -> TensorDictBase:
        if self.key not in info_dict:
            raise missing_cost_error(self.key, f"the env's info dict (keys: {sorted(info_dict)})")
        missing = [flag for flag in self.flags if flag not in info_dict]
        if missing:
            raise KeyError(
                f"event flag(s) {missing} missing from the env's info dict (keys: "
                f"{sorted(info_dict)})."
            )
        tensordict.set(self.key, torch.as_tensor(info_dict[self.key], dtype=torch.float64))
        for flag in self.flags:
            tensordict.set(flag, torch.tensor([bool(info_dict[flag])]))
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
