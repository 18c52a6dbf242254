"""What the natively batched pure-torch CMDPs share (``ToyHazard-v0``, ``SpeedLimit*-v0``)."""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

__all__ = ["BatchedCMDP"]


class BatchedCMDP(EnvBase):
    """A natively batched CMDP in tensor ops: its specs, generator and step outputs.

    The observation ``"observation"`` (``batch + (OBS_DIM,)``) and the cost ``"cost"``
    (float32, shaped like ``"reward"``, 0 at reset) are observation entries; the action box is
    ``[-1, 1]^ACTION_DIM``; all randomness comes from the env's own ``torch.Generator``, so
    seeded runs do not depend on the global RNG. Subclasses set ``OBS_DIM`` and ``ACTION_DIM``
    before calling ``__init__`` and seed through :meth:`_set_seed` once their state exists.

    Examples:
        >>> from coxq_torchrl.envs import ToyHazardEnv
        >>> env = ToyHazardEnv(batch_size=[2], seed=0)
        >>> isinstance(env, BatchedCMDP), env.action_spec.shape
        (True, torch.Size([2, 2]))
    """

    OBS_DIM: int
    ACTION_DIM: int

    def __init__(self, *, batch_size: torch.Size, device: str | torch.device) -> None:
        super().__init__(device=device, batch_size=batch_size)
        bs, dev = self.batch_size, self.device
        self._rng = torch.Generator(device=dev)
        self._make_specs()
        self._t = torch.zeros(*bs, 1, dtype=torch.int64, device=dev)
        self._zeros = torch.zeros(*bs, 1, dtype=torch.float32, device=dev)
        self._false = torch.zeros(*bs, 1, dtype=torch.bool, device=dev)

    def _make_specs(self) -> None:
        bs, dev = self.batch_size, self.device
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*bs, self.OBS_DIM), dtype=torch.float32, device=dev),
            cost=Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev),
            shape=bs,
            device=dev,
        )
        self.action_spec = Bounded(
            low=-1.0, high=1.0, shape=(*bs, self.ACTION_DIM), dtype=torch.float32, device=dev
        )
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=torch.float32, device=dev)
        self.full_done_spec = Composite(
            done=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            terminated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            truncated=Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=dev),
            shape=bs,
            device=dev,
        )

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self._rng.seed()
        else:
            self._rng.manual_seed(int(seed))

    def _reset_output(self, observation: torch.Tensor) -> TensorDict:
        """A reset's output: ``observation``, no cost, nothing done."""
        return TensorDict(
            {
                "observation": observation,
                "cost": self._zeros.clone(),
                "done": self._false.clone(),
                "terminated": self._false.clone(),
                "truncated": self._false.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    def _step_output(self, observation: torch.Tensor, cost: torch.Tensor, reward: torch.Tensor,
                     truncated: torch.Tensor) -> TensorDict:
        """A step's output; these tasks never terminate, they end by truncation."""
        return TensorDict(
            {
                "observation": observation,
                "cost": cost,
                "reward": reward,
                "done": truncated.clone(),
                "terminated": self._false.clone(),
                "truncated": truncated,
            },
            batch_size=self.batch_size,
            device=self.device,
        )
