"""EpisodeBudgetShield: once an episode's cost allowance is spent, collect the rest of it with a
fallback behaviour (the warm-up's uniform actions, or the cheapest of them by the cost critics)."""

from __future__ import annotations

import math
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, TensorSpec

from coxq_torchrl.functional.bounds import cost_cvar, reward_mean
from coxq_torchrl.modules.critic_source import ExplorationCritics

__all__ = ["EpisodeBudgetShield", "check_shield_options", "SHIELD_FALLBACKS", "SHIELD_TRIGGERS"]

SHIELD_FALLBACKS = ("uniform", "min_cost")
SHIELD_TRIGGERS = ("episode", "ledger")


def check_shield_options(
    episode_cost_limit: float,
    threshold: float,
    fallback: str = "uniform",
    num_candidates: int = 32,
    tolerance: float = 0.0,
    strict_threshold: float | None = None,
    trigger: str = "episode",
) -> tuple[float, float]:
    """``(D, ρ)`` as floats; a ``ValueError`` naming the argument unless both are finite > 0,
    ``fallback`` is one of :data:`SHIELD_FALLBACKS`, ``num_candidates`` an integer in
    ``[1, 4096]``, ``tolerance`` a finite number >= 0 and ``strict_threshold`` ``None`` or a
    finite number >= ``threshold``, and ``trigger`` one of :data:`SHIELD_TRIGGERS`."""
    if trigger not in SHIELD_TRIGGERS:
        raise ValueError(f"trigger must be one of {list(SHIELD_TRIGGERS)}, got {trigger!r}.")
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, (int, float))
        or not math.isfinite(tolerance)
        or tolerance < 0
    ):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}.")
    if strict_threshold is not None and (
        isinstance(strict_threshold, bool)
        or not isinstance(strict_threshold, (int, float))
        or not math.isfinite(strict_threshold)
        or not (isinstance(threshold, (int, float)) and strict_threshold >= threshold)
    ):
        raise ValueError(
            f"strict_threshold must be null (no strict stage) or a finite number >= threshold "
            f"({threshold!r}), got {strict_threshold!r}."
        )
    if fallback not in SHIELD_FALLBACKS:
        raise ValueError(f"fallback must be one of {list(SHIELD_FALLBACKS)}, got {fallback!r}.")
    if (
        isinstance(num_candidates, bool)
        or not isinstance(num_candidates, int)
        or not 1 <= num_candidates <= 4096
    ):
        raise ValueError(f"num_candidates must be an integer in [1, 4096], got {num_candidates!r}.")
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
    r"""Replace the collection action by a fallback once the episode's cost reaches a limit.

    Beyond the paper. COX-Q's critics learn the cost from the data they have seen; right after
    the random warm-up they have seen little or none, so nothing in the learned policy (or in
    its exploration shift) stops the first episodes from spending several times the limit
    ``D``. This module reads what has actually been paid: the running cost of the current
    episode ``C_t = Σ_{k<t} c_k`` (the ``"episode_cost"`` entry every env of the project
    carries), and for every env with

    .. math::  C_t \ge ρ\, D

    it replaces the policy's action by a fallback for the rest of that episode. It is a shield
    with a backup behaviour in the sense of Alshiekh et al. (2018), triggered by the cost
    already paid instead of a model of the dynamics (docs/ALGORITHM.md, "Beyond the paper: a
    fallback once an episode's allowance is spent"). Two fallbacks:

    - ``"uniform"``: a draw from the uniform distribution on the action box, the behaviour of
      the warm-up, whose own cost per episode the run has measured (``algo=coxq_shield``,
      ``ρ = 0.8``).
    - ``"min_cost"``: of ``K = num_candidates`` such uniform draws, the cheapest by the live
      critics of ``critics`` (the loss): among the draws whose ``Q_c^CVaR(s, a)`` is within
      ``κ d`` of the lowest (``κ = tolerance``, ``d`` the critics' ``q_cost_limit``), the one
      with the highest ``Q_r^mean(s, a)``; ``κ = 0`` is the plain arg-min of the cost. It is
      the recovery action of Recovery RL (Thananjeyan et al., 2021), chosen by sampling
      instead of a trained recovery policy (``algo=coxq_recovery``). Where the critics know
      nothing yet the pick is as good as a uniform draw; where they have learned which actions
      lead out of what costs, the episode leaves it within a few steps instead of wandering,
      and with ``κ > 0`` it goes on towards reward among the actions that cost no more.

    The executed action is what is written under ``action_key``, so the replay buffer and the
    critics see the transitions that really happened: nothing about the loss changes. The
    policy being evaluated (the actor's mean) is never shielded; only collection is. A shield
    that does not fire draws no random number and evaluates no critic.

    It writes ``shielded_key`` (bool, ``batch + (1,)``), true where the action was replaced.

    **When it is the wrong tool.** The uniform fallback is only as safe as the uniform
    behaviour from the states where it fires. Where drag or friction brings the agent back
    under a speed limit it ends the costly steps within a few; where the learned policy has
    driven into a hazard region, a random walk may stay there and pay on every step (the
    project's toy CMDP), and where random actions themselves cost more than ``D`` per episode
    (a hazard-dense navigation layout) it spends more, not less. ``"min_cost"`` is only as good
    as the cost critics' ranking of actions, and it steers away from cost, not towards reward:
    on a speed-limit task it brakes hard for the rest of the episode.

    Args:
        action_spec: the env's action spec (a bounded box; its batch size may be the env's).
        episode_cost_limit: ``D``, the episodic cost limit (``> 0``).

    Keyword Args:
        threshold: ``ρ``, the fraction of ``D`` at which the fallback starts (``> 0``, default
            1: the episode's whole allowance; below 1 leaves room for the costly steps the
            fallback may take before it has slowed down).
        fallback: ``"uniform"`` (default) or ``"min_cost"``.
        critics: with ``fallback="min_cost"``, what evaluates the cost critics
            (:class:`~coxq_torchrl.modules.ExplorationCritics`: ``critic_quantiles`` and
            ``cvar_fraction``, as :class:`~coxq_torchrl.objectives.TQCCostLoss` has); held by
            reference, not as a submodule, so the shield has no parameters of its own.
        num_candidates: ``K``, uniform draws ranked by ``"min_cost"`` (default 32).
        tolerance: ``κ >= 0``, how far above the cheapest draw's cost value (in units of
            ``d``) ``"min_cost"`` still takes a draw for its reward value (default 0).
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

        The recovery fallback, with cost critics that charge ``a^2`` (one critic, two slots):

        >>> class Critics:  # cost a^2, reward a (one critic, two slots), d = 1
        ...     cvar_fraction, q_cost_limit = 1.0, torch.tensor(1.0)
        ...     def critic_quantiles(self, tensordict, action, *, signal):
        ...         value = action.square() if signal == "cost" else action
        ...         return value.sum(-1, keepdim=True).expand(*action.shape[:-1], 2)[None]
        >>> shield = EpisodeBudgetShield(spec, 5.0, fallback="min_cost", critics=Critics(),
        ...                              num_candidates=256)
        >>> bool(shield(td)["action"][1].abs() < 0.05)  # the cheapest of 256 draws: near 0
        True
        >>> shield.tolerance = 0.25  # costs up to 0.25 above the cheapest: |a| <= 0.5
        >>> a = shield(td)["action"][1].item()  # the most rewarding of those: near 0.5
        >>> 0.4 < a < 0.51
        True
    """

    def __init__(
        self,
        action_spec: TensorSpec,
        episode_cost_limit: float,
        *,
        threshold: float = 1.0,
        fallback: Literal["uniform", "min_cost"] = "uniform",
        critics: ExplorationCritics | None = None,
        num_candidates: int = 32,
        tolerance: float = 0.0,
        strict_threshold: float | None = None,
        trigger: Literal["episode", "ledger"] = "episode",
        episode_threshold: float | None = None,
        resolution: float = 0.0,
        budget_left_key: NestedKey = "budget_left",
        recent_cost_key: NestedKey = "recent_episode_cost",
        episode_cost_key: NestedKey = "episode_cost",
        action_key: NestedKey = "action",
        shielded_key: NestedKey = "shielded",
    ) -> None:
        super().__init__()
        self.episode_cost_limit, self.threshold = check_shield_options(
            episode_cost_limit, threshold, fallback, num_candidates, tolerance, strict_threshold,
            trigger)
        if not isinstance(action_spec, Bounded):
            raise ValueError(
                f"action_spec must be a bounded box (torchrl Bounded), "
                f"got {type(action_spec).__name__}; the fallback draws uniformly inside it."
            )
        if fallback == "min_cost" and not (
            callable(getattr(critics, "critic_quantiles", None))
            and hasattr(critics, "cvar_fraction")
        ):
            raise ValueError(
                f"fallback='min_cost' ranks its draws by the cost critics: pass critics= (the "
                f"loss, e.g. TQCCostLoss, with critic_quantiles and cvar_fraction), got "
                f"{type(critics).__name__}."
            )
        low, high = action_spec.space.low, action_spec.space.high
        shape = action_spec.shape[-1:]
        self.register_buffer("low", low.reshape(-1, *shape)[0].detach().clone(), persistent=False)
        self.register_buffer("high", high.reshape(-1, *shape)[0].detach().clone(),
                             persistent=False)
        self.fallback = fallback
        # A plain reference, not a submodule: the shield's state_dict stays empty.
        self.__dict__["critics"] = critics
        self.num_candidates = num_candidates
        self.tolerance = float(tolerance)
        self.strict_threshold = None if strict_threshold is None else float(strict_threshold)
        self.episode_cost_key = episode_cost_key
        self.action_key = action_key
        self.shielded_key = shielded_key
        self.trigger = trigger
        for name, value in (("episode_threshold", episode_threshold), ("resolution", resolution)):
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value) or value < 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}.")
        self.episode_threshold = None if episode_threshold is None else float(episode_threshold)
        self.resolution = float(resolution)
        self.budget_left_key, self.recent_cost_key = budget_left_key, recent_cost_key
        keys = [episode_cost_key] if trigger == "episode" else [budget_left_key, recent_cost_key]
        self.in_keys = [*keys, action_key]
        self.out_keys = [action_key, shielded_key]

    @property
    def limit(self) -> float:
        """``ρ D``: the running episode cost at which the fallback starts."""
        return self.threshold * self.episode_cost_limit

    def _uniform(self, action: torch.Tensor, *lead: int) -> torch.Tensor:
        low, high = self.low.to(action), self.high.to(action)
        noise = torch.rand(*lead, *action.shape, dtype=action.dtype, device=action.device)
        return low + (high - low) * noise

    @torch.no_grad()
    def _cheapest(
        self, tensordict: TensorDictBase, action: torch.Tensor, spent: torch.Tensor | None
    ) -> torch.Tensor:
        """Of ``K`` uniform draws per env, the one the cost critics rate lowest."""
        k = self.num_candidates
        draws = self._uniform(action, k)  # (K, *B, A)
        inputs = tensordict.expand(k, *tensordict.batch_size)
        q = self.critics.critic_quantiles(inputs, draws, signal="cost")  # (N, K, *B, M)
        cost = cost_cvar(q, self.critics.cvar_fraction)  # (K, *B)
        slack = self.tolerance * float(self.critics.q_cost_limit)
        if self.strict_threshold is not None and spent is not None:
            # From rho_s D on, the cheapest draw only: the tolerant stage did not stop paying.
            strict_limit = self.strict_threshold * self.episode_cost_limit
            strict = spent.reshape(cost.shape[1:]) >= strict_limit
            slack = torch.where(strict, 0.0, slack).to(cost)
        if self.tolerance > 0:
            reward = reward_mean(self.critics.critic_quantiles(inputs, draws, signal="reward"))
            cheap = cost <= cost.min(0).values + slack
            best = reward.masked_fill(~cheap, float("-inf")).argmax(0)  # (*B,)
        else:
            best = cost.argmin(0)  # (*B,)
        if self.resolution > 0:
            # Critics that do not tell the draws apart (right after a cost-free warm-up) do
            # not rank them: the arg-min of their noise may be full throttle. Take a plain
            # uniform draw (the first) there.
            spread = cost.max(0).values - cost.min(0).values
            unresolved = spread < self.resolution * float(self.critics.q_cost_limit)
            best = torch.where(unresolved, 0, best)
        index = best.reshape(1, *best.shape, 1).expand(1, *action.shape)
        return draws.gather(0, index).squeeze(0)

    def _ledger(self, tensordict: TensorDictBase) -> torch.Tensor:
        left = tensordict.get(self.budget_left_key, None)
        recent = tensordict.get(self.recent_cost_key, None)
        if left is None or recent is None:
            missing = self.budget_left_key if left is None else self.recent_cost_key
            raise KeyError(
                f"EpisodeBudgetShield(trigger='ledger') needs {missing!r} in the policy's input; "
                f"add coxq_torchrl.transforms.CollectionBudgetLedger to the training env, or "
                f"use trigger='episode'."
            )
        return (left <= 0) | (recent >= self.limit)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        spent = tensordict.get(self.episode_cost_key, None)
        if self.trigger == "ledger":
            shielded = self._ledger(tensordict)
            if self.episode_threshold is not None and spent is not None:
                shielded = shielded | (spent >= self.episode_threshold * self.episode_cost_limit)
        elif spent is None:
            raise KeyError(
                f"EpisodeBudgetShield needs the running episode cost {self.episode_cost_key!r} "
                f"in the policy's input; add coxq_torchrl.transforms.EpisodeSum() to the env "
                f"(coxq_torchrl.envs.make_env does), or set episode_cost_key."
            )
        else:
            shielded = spent >= self.limit  # batch + (1,), like the cost
        action = tensordict.get(self.action_key)
        if shielded.shape[-1:] != (1,):
            shielded = shielded.unsqueeze(-1)
        if shielded.any():
            if self.fallback == "uniform":
                draw = self._uniform(action)
            else:
                draw = self._cheapest(tensordict, action, spent)
            action = torch.where(shielded, draw, action)
            tensordict.set(self.action_key, action)
        tensordict.set(self.shielded_key, shielded)
        return tensordict
