"""The canonical per-step cost entry: float32, shaped exactly like the reward."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform

from coxq_torchrl.errors import missing_cost_error

__all__ = ["CostSignal", "NonFiniteSignalError", "missing_cost_error"]


class NonFiniteSignalError(ValueError):
    """An env emitted a NaN or infinite reward, cost or observation.

    Attributes:
        key: the entry that is not finite.
        env_index: the index (in the env's batch dims) of the first env that emitted it, an
            ``int`` for one batch dim, a tuple for several, ``None`` for an unbatched env.
    """

    def __init__(self, message: str, key: NestedKey, env_index) -> None:
        super().__init__(message)
        self.key, self.env_index = key, env_index


def _first_bad(value: torch.Tensor, batch_dims: int):
    """Index (over the batch dims) and the value of the first non-finite element."""
    pos = tuple(int(i) for i in (~torch.isfinite(value)).nonzero()[0])
    index = pos[:batch_dims]
    return (None if not index else index[0] if len(index) == 1 else index), value[pos].item()


class CostSignal(Transform):
    """Turn whatever cost entry an environment emits into the project's canonical one.

    Environments report the per-step cost in different forms: TorchRL's ``SafetyGymnasiumEnv``
    writes a float64 scalar ``"cost"``, a gymnasium info entry read by
    :class:`~coxq_torchrl.envs.CostInfoReader` is a float64 scalar too, and a batched env adds
    leading dims. Downstream code (losses, budgets, episode sums) assumes one form, so this
    transform casts the entry to float32 and reshapes it to the reward's shape (trailing dim 1),
    in the step output and at reset (docs/ALGORITHM.md, "Data contract"). The observation spec
    is rewritten to match.

    A non-finite cost, reward or observation is an error too (:class:`NonFiniteSignalError`,
    naming the key, the env index and its episode step), because one NaN reaching the critics
    makes every later number NaN while the summed cost looks perfectly safe. It costs one
    ``isfinite`` reduction per floating-point entry per step.

    A missing cost is an error, never a zero: building the transformed spec fails with a
    ``KeyError`` if the parent env does not declare the key, and so does a step or reset whose
    output lacks it.

    Args:
        cost_key: the cost entry, read and written in place. Defaults to ``"cost"``.
        reward_key: the reward entry whose shape the cost takes. Defaults to ``"reward"``.

    Examples:
        >>> from torchrl.envs import TransformedEnv
        >>> from coxq_torchrl.envs import make_env
        >>> from coxq_torchrl.envs.toy_hazard import ToyHazardEnv
        >>> env = TransformedEnv(ToyHazardEnv(batch_size=[3]), CostSignal())
        >>> td = env.rollout(2)
        >>> td["next", "cost"].shape, td["next", "cost"].dtype
        (torch.Size([3, 2, 1]), torch.float32)
    """

    def __init__(self, cost_key: NestedKey = "cost", reward_key: NestedKey = "reward") -> None:
        super().__init__(in_keys=[cost_key], out_keys=[cost_key])
        self.cost_key = cost_key
        self.reward_key = reward_key

    def _event_shape(self) -> torch.Size:
        """The reward's shape without the env's batch dims (usually ``(1,)``)."""
        parent = self.parent
        if parent is None:
            raise RuntimeError("CostSignal must be attached to an environment before use.")
        reward_spec = parent.full_reward_spec
        if self.reward_key not in reward_spec.keys(True, True):
            raise KeyError(
                f"CostSignal(reward_key={self.reward_key!r}): the env has no such reward entry; "
                f"reward keys are {list(parent.reward_keys)}."
            )
        return reward_spec[self.reward_key].shape[len(parent.batch_size) :]

    def _canonical(self, data: TensorDictBase, where: str) -> TensorDictBase:
        cost = data.get(self.cost_key, None)
        if cost is None:
            raise missing_cost_error(self.cost_key, where)
        shape = (*data.batch_size, *self._event_shape())
        if cost.numel() != torch.Size(shape).numel():
            raise ValueError(
                f"cost entry {self.cost_key!r} has shape {tuple(cost.shape)}, which cannot be "
                f"reshaped to the reward's shape {shape}: the env must emit one cost per reward."
            )
        data.set(self.cost_key, cost.to(torch.float32).reshape(shape))
        return data

    def _check_finite(self, data: TensorDictBase, where: str, step_td=None) -> None:
        """Raise :class:`NonFiniteSignalError` on the first non-finite floating-point entry."""
        for key, value in data.items(True, True):
            if not (isinstance(value, torch.Tensor) and value.is_floating_point()):
                continue
            # A sum is NaN or infinite when an element is (the cheapest check: one op). A sum
            # that overflows from finite elements only leads to the exact check below.
            if math.isfinite(value.sum().item()) or bool(torch.isfinite(value).all()):
                continue
            index, bad = _first_bad(value, data.batch_dims)
            step = ""
            if step_td is not None and "step_count" in step_td.keys():
                count = step_td.get("step_count")
                count = count if index is None else count[index]
                step = f", episode step {int(count.reshape(-1)[0]) + 1}"
            env = "" if index is None else f" at env index {index}"
            kind = "cost" if key == self.cost_key else (
                "reward" if key == self.reward_key else "observation")
            raise NonFiniteSignalError(
                f"non-finite {kind} {key!r} ({bad}) in {where}{env}{step}: the environment "
                f"diverged or emitted an invalid value",
                key,
                index,
            )

    def _step(
        self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
    ) -> TensorDictBase:
        self._check_finite(next_tensordict, "the step output", tensordict)
        return self._canonical(next_tensordict, "the step output")

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        self._check_finite(tensordict_reset, "the reset output")
        return self._canonical(tensordict_reset, "the reset output")

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        # Used when the transform is applied outside an env (e.g. on stored data).
        return self._canonical(next_tensordict, "the input tensordict")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        if self.cost_key not in observation_spec.keys(True, True):
            raise missing_cost_error(self.cost_key, "the environment's observation spec")
        parent = self.parent
        observation_spec[self.cost_key] = Unbounded(
            shape=(*parent.batch_size, *self._event_shape()),
            dtype=torch.float32,
            device=observation_spec.device,
        )
        return observation_spec


def transition_costs(
    tensordict: TensorDictBase | None,
    next_tensordict: TensorDictBase,
    cost_key: NestedKey,
    owner: str,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """A step's cost entry, checked, and the mask of the env copies that moved.

    For the env transforms that keep a record of what is collected (``CostRecentBudget``,
    ``CollectionBudgetLedger``): the cost must be in the step output, one per transition
    (``owner`` names the transform in the error); the mask is the input's partial-step entry
    ``"_step"`` flattened to the batch, ``None`` where every copy moved.
    """
    cost = next_tensordict.get(cost_key, None)
    if cost is None:
        raise missing_cost_error(cost_key, "the step output")
    batch = next_tensordict.batch_size
    if cost.numel() != batch.numel():
        raise ValueError(
            f"{owner} expects one cost per transition: {cost_key!r} has shape "
            f"{tuple(cost.shape)} for a batch of {tuple(batch)}."
        )
    moved = tensordict.get("_step", None) if tensordict is not None else None
    if moved is not None and moved.numel() == batch.numel():
        return cost, moved.reshape(-1).to(cost.device).bool()
    return cost, None
