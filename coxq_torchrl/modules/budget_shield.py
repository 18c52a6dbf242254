"""EpisodeBudgetShield: collect the rest of an episode with the warm-up's behaviour once its
cost allowance is spent."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, TensorSpec

__all__ = ["EpisodeBudgetShield", "check_shield_options"]


def check_shield_options(episode_cost_limit: float, threshold: float) -> tuple[float, float]:
    """``(D, ρ)`` as floats; a ``ValueError`` naming the argument unless both are finite > 0."""
    for name, value in (("episode_cost_limit", episode_cost_limit), ("threshold", threshold)):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    return float(episode_cost_limit), float(threshold)


class EpisodeBudgetShield(TensorDictModuleBase):
    r"""Replace the collection action by a uniform draw once the episode's cost reaches a limit.

    Beyond the paper. COX-Q's critics learn the cost from the data they have seen; right after
    the random warm-up they have seen little or none, so nothing in the learned policy (or in
    its exploration shift) stops the first episodes from spending several times the limit
    ``D``. This module reads what has actually been paid: the running cost of the current
    episode ``C_t = Σ_{k<t} c_k`` (the ``"episode_cost"`` entry every env of the project
    carries), and for every env with

    .. math::  C_t \ge ρ\, D

    it replaces the policy's action by a draw from the uniform distribution on the action box,
    the behaviour of the warm-up (whose own cost per episode the run has measured), for the
    rest of that episode. An episode then pays at most ``ρ D`` plus what it pays while the
    fallback behaviour slows it down, whatever the critics believe. It is a shield with a
    backup behaviour in the sense of Alshiekh et al. (2018), triggered by the cost already paid
    instead of a model of the dynamics (docs/ALGORITHM.md, "Beyond the paper: the warm-up's
    behaviour once an episode's allowance is spent"; ``algo=coxq_shield`` uses ``ρ = 0.8``).

    The executed action is what is written under ``action_key``, so the replay buffer and the
    critics see the transitions that really happened: nothing about the loss changes. The
    policy being evaluated (the actor's mean) is never shielded; only collection is.

    It writes ``shielded_key`` (bool, ``batch + (1,)``), true where the action was replaced.

    **When it is the wrong tool.** The fallback is only as safe as the uniform behaviour from
    the states where it fires. Where drag or friction brings the agent back under a speed limit
    it ends the costly steps within a few; where the learned policy has driven into a hazard
    region, a random walk may stay there and pay on every step (the project's toy CMDP), and
    where random actions themselves cost more than ``D`` per episode (a hazard-dense navigation
    layout) it spends more, not less. There, floor λ with
    :class:`~coxq_torchrl.objectives.CollectionCostFloor` instead.

    Args:
        action_spec: the env's action spec (a bounded box; its batch size may be the env's).
        episode_cost_limit: ``D``, the episodic cost limit (``> 0``).

    Keyword Args:
        threshold: ``ρ``, the fraction of ``D`` at which the fallback starts (``> 0``, default
            1: the episode's whole allowance; below 1 leaves room for the costly steps the
            fallback may take before it has slowed down).
        episode_cost_key: the running episode cost (default ``"episode_cost"``).
        action_key: the action to replace (default ``"action"``).
        shielded_key: where the mask goes (default ``"shielded"``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> spec = Bounded(-1.0, 1.0, shape=(1,))
        >>> shield = EpisodeBudgetShield(spec, 5.0)
        >>> td = TensorDict({"episode_cost": torch.tensor([[0.0], [5.0]]),
        ...                  "action": torch.full((2, 1), 3.0)}, batch_size=[2])
        >>> out = shield(td)
        >>> out["shielded"].squeeze(-1).tolist(), out["action"][0].item()
        ([False, True], 3.0)
        >>> bool(out["action"][1].abs() <= 1)
        True
    """

    def __init__(
        self,
        action_spec: TensorSpec,
        episode_cost_limit: float,
        *,
        threshold: float = 1.0,
        episode_cost_key: NestedKey = "episode_cost",
        action_key: NestedKey = "action",
        shielded_key: NestedKey = "shielded",
    ) -> None:
        super().__init__()
        self.episode_cost_limit, self.threshold = check_shield_options(
            episode_cost_limit, threshold)
        if not isinstance(action_spec, Bounded):
            raise ValueError(
                f"action_spec must be a bounded box (torchrl Bounded), "
                f"got {type(action_spec).__name__}; the fallback draws uniformly inside it."
            )
        low, high = action_spec.space.low, action_spec.space.high
        shape = action_spec.shape[-1:]
        self.register_buffer("low", low.reshape(-1, *shape)[0].detach().clone(), persistent=False)
        self.register_buffer("high", high.reshape(-1, *shape)[0].detach().clone(),
                             persistent=False)
        self.episode_cost_key = episode_cost_key
        self.action_key = action_key
        self.shielded_key = shielded_key
        self.in_keys = [episode_cost_key, action_key]
        self.out_keys = [action_key, shielded_key]

    @property
    def limit(self) -> float:
        """``ρ D``: the running episode cost at which the fallback starts."""
        return self.threshold * self.episode_cost_limit

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        spent = tensordict.get(self.episode_cost_key, None)
        if spent is None:
            raise KeyError(
                f"EpisodeBudgetShield needs the running episode cost {self.episode_cost_key!r} "
                f"in the policy's input; add coxq_torchrl.transforms.EpisodeSum() to the env "
                f"(coxq_torchrl.envs.make_env does), or set episode_cost_key."
            )
        action = tensordict.get(self.action_key)
        shielded = spent >= self.limit  # batch + (1,), like the cost
        if shielded.shape[-1:] != (1,):
            shielded = shielded.unsqueeze(-1)
        if shielded.any():
            low, high = self.low.to(action), self.high.to(action)
            draw = low + (high - low) * torch.rand_like(action)
            action = torch.where(shielded, draw, action)
            tensordict.set(self.action_key, action)
        tensordict.set(self.shielded_key, shielded)
        return tensordict
