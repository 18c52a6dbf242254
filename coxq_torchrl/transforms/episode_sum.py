"""Per-episode sums of reward and cost (a ``RewardSum`` that also accepts observation keys)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, expand_as_right
from torchrl.data import Composite
from torchrl.envs.transforms import RewardSum

__all__ = ["EpisodeSum"]


class EpisodeSum(RewardSum):
    """Running sums over the current episode of reward *and* observation entries.

    TorchRL's :class:`~torchrl.envs.transforms.RewardSum` only sums entries of the reward spec, but
    the per-step cost is an observation entry here (docs/ALGORITHM.md, "Data contract"). This
    variant looks each ``in_key`` up in the reward spec first, then in the observation spec, and
    otherwise behaves like ``RewardSum``: ``out = previous out + in`` on every step, reset to zero
    where an episode starts (partial resets of batched envs included).

    Args:
        in_keys: the per-step entries to sum. Defaults to ``["reward", "cost"]``.
        out_keys: where the sums go. Defaults to ``["episode_reward", "episode_cost"]``.

    Examples:
        >>> from torchrl.envs import TransformedEnv, Compose
        >>> from coxq_torchrl.envs.toy_hazard import ToyHazardEnv
        >>> from coxq_torchrl.transforms import CostSignal
        >>> env = TransformedEnv(ToyHazardEnv(), Compose(CostSignal(), EpisodeSum()))
        >>> td = env.rollout(5)
        >>> bool((td["next", "episode_cost"][-1] == td["next", "cost"].sum(0)).all())
        True
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        if in_keys is None:
            in_keys = ["reward", "cost"]
        if out_keys is None:
            out_keys = ["episode_reward", "episode_cost"]
        if len(in_keys) != len(out_keys):
            raise ValueError(
                f"EpisodeSum needs one out_key per in_key; got in_keys={list(in_keys)} and "
                f"out_keys={list(out_keys)}."
            )
        super().__init__(in_keys=list(in_keys), out_keys=list(out_keys))

    def _source_spec(self, in_key: NestedKey):
        parent = self.parent
        for spec in (parent.full_reward_spec, parent.full_observation_spec):
            if in_key in spec.keys(True, True):
                return spec[in_key]
        raise KeyError(
            f"EpisodeSum: {in_key!r} is neither a reward nor an observation entry of the env "
            f"(rewards: {list(parent.reward_keys)}, observations: "
            f"{list(parent.full_observation_spec.keys(True, True))})."
        )

    def _generate_episode_reward_spec(self) -> Composite:
        out = Composite()
        for in_key, out_key in zip(self.in_keys, self.out_keys, strict=True):
            out[out_key] = self._source_spec(in_key).clone()
        return out

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        for in_key, reset_key, out_key in zip(
            self.in_keys, self.reset_keys, self.out_keys, strict=True
        ):
            value = tensordict.get(out_key, default=None)
            if value is None:
                value = self._source_spec(in_key).zero()
            else:
                # No "_reset" entry means the whole batch restarts (a plain env.reset()).
                _reset = tensordict.get(reset_key, None)
                if _reset is None:
                    value = torch.zeros_like(value)
                else:
                    _reset = _reset.reshape(*_reset.shape[: value.ndim - 1], -1).any(-1)
                    value = torch.where(expand_as_right(~_reset, value), value, 0.0)
            tensordict_reset.set(out_key, value)
        return tensordict_reset
