"""EpisodeBudgetShield: where the collection budget is spent, a fallback action replaces the
policy's (the warm-up's uniform draw, or the cheapest of several by the cost critics)."""

from __future__ import annotations

import math
from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.data import Bounded, TensorSpec

from coxq_torchrl.functional.bounds import cost_cvar
from coxq_torchrl.modules.critic_source import ExplorationCritics

__all__ = ["EpisodeBudgetShield", "check_shield_options", "SHIELD_FALLBACKS", "SHIELD_TRIGGERS"]

SHIELD_FALLBACKS = ("uniform", "min_cost")
SHIELD_TRIGGERS = ("episode", "ledger")


def check_shield_options(
    episode_cost_limit: float,
    threshold: float,
    fallback: str = "uniform",
    num_candidates: int = 32,
    trigger: str = "episode",
    episode_threshold: float | None = None,
) -> tuple[float, float]:
    """``(D, ρ)`` as floats; a ``ValueError`` naming the argument unless both are finite > 0,
    ``fallback`` is one of :data:`SHIELD_FALLBACKS`, ``num_candidates`` an integer in
    ``[1, 4096]``, ``trigger`` one of :data:`SHIELD_TRIGGERS` and ``episode_threshold`` either
    ``None`` or, with ``trigger="ledger"``, finite > 0."""
    for name, value in (("episode_cost_limit", episode_cost_limit), ("threshold", threshold)):
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or value <= 0
        ):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}.")
    if fallback not in SHIELD_FALLBACKS:
        raise ValueError(f"fallback must be one of {list(SHIELD_FALLBACKS)}, got {fallback!r}.")
    if (
        isinstance(num_candidates, bool)
        or not isinstance(num_candidates, int)
        or not 1 <= num_candidates <= 4096
    ):
        raise ValueError(f"num_candidates must be an integer in [1, 4096], got {num_candidates!r}.")
    if trigger not in SHIELD_TRIGGERS:
        raise ValueError(f"trigger must be one of {list(SHIELD_TRIGGERS)}, got {trigger!r}.")
    if episode_threshold is not None:
        if trigger != "ledger":
            raise ValueError(
                f"episode_threshold is the ledger trigger's per-episode cap; with "
                f"trigger={trigger!r} set threshold instead, got episode_threshold="
                f"{episode_threshold!r}.")
        if (isinstance(episode_threshold, bool)
                or not isinstance(episode_threshold, (int, float))
                or not math.isfinite(episode_threshold) or episode_threshold <= 0):
            raise ValueError(
                f"episode_threshold must be a finite number > 0 or None, got "
                f"{episode_threshold!r}.")
    return float(episode_cost_limit), float(threshold)


class EpisodeBudgetShield(TensorDictModuleBase):
    r"""Replace the collection action by a fallback where the collection budget is spent.

    Beyond the paper. COX-Q's critics learn the cost from the data they have seen; right after
    the random warm-up they have seen little or none, so nothing in the learned policy (or in
    its exploration shift) stops the first episodes from spending several times the limit
    ``D``. This module reads what has actually been paid and, for every env copy where the
    trigger holds, replaces the policy's action by a fallback. It is a shield with a backup
    behaviour in the sense of Alshiekh et al. (2018), triggered by the cost already paid
    instead of a model of the dynamics (docs/ALGORITHM.md, "Beyond the paper: a fallback once
    the collection allowance is spent").

    Triggers (``ρ = threshold``):

    - ``"episode"``: the running cost of the copy's current episode ``C_t = Σ_{k<t} c_k`` (the
      ``"episode_cost"`` entry every env of the project carries) has reached ``ρ D``; as
      ``C_t`` only grows, the fallback then acts until the episode ends (``algo=coxq_shield``,
      ``ρ = 0.8``).
    - ``"ledger"``: the run's ledger, kept by
      :class:`~coxq_torchrl.transforms.CollectionBudgetLedger` on the training env, says the
      budget line is spent (``budget_left <= 0``) or the recent cost per episode is at
      ``ρ D`` (``recent_episode_cost >= ρ D``); the fallback acts on every copy while that
      holds, and the policy's action is back as soon as it does not (``algo=coxq_ledger``,
      ``ρ = 1.6``). Savings are banked: a run that has spent less than its line may spend more
      in one episode. With ``episode_threshold = ρ_e`` the fallback also acts on each copy whose
      own episode has spent ``ρ_e D`` (``C_t >= ρ_e D``, as ``"episode"``), for the costly
      bursts the pooled rate answers late (``algo=coxq_guard``, ``ρ_e = 1.2``, with the
      ledger's ``rate_start`` at the warm-up's end).

    Fallbacks:

    - ``"uniform"``: a draw from the uniform distribution on the action box, the behaviour of
      the warm-up, whose own cost per episode the run has measured.
    - ``"min_cost"``: of ``K = num_candidates`` uniform draws, the one with the lowest
      ``Q_c^CVaR(s, a)`` by the live cost critics of ``critics`` (the loss): the recovery action
      of Recovery RL (Thananjeyan et al., 2021), chosen by sampling instead of a trained
      recovery policy. Where the critics have learned which actions lead out of what costs, the
      copy leaves it within a few steps instead of wandering.

    The executed action is what is written under ``action_key``, so the replay buffer and the
    critics see the transitions that really happened: nothing about the loss changes. The
    policy being evaluated (the actor's mean) is never shielded; only collection is. A shield
    that does not fire draws no random number and evaluates no critic.

    It writes ``shielded_key`` (bool, ``batch + (1,)``), true where the action was replaced.

    **When it is the wrong tool.** The uniform fallback is only as safe as the uniform
    behaviour from the states where it fires: where drag or friction brings the agent back under
    a speed limit it ends the costly steps within a few; where the learned policy has driven
    into a hazard region a random walk may stay there and pay on every step (the project's toy
    CMDP). ``"min_cost"`` is only as good as the cost critics' ranking of actions: right after a
    warm-up that paid no cost they rank nothing, and the arg-min of their noise may keep
    paying; once they know, it steers away from cost, not towards reward (on a speed-limit
    task it brakes for the rest of the episode, and the runs' return falls). The measured
    trade-offs are in docs/results/budget/.

    Args:
        action_spec: the env's action spec (a bounded box; its batch size may be the env's).
        episode_cost_limit: ``D``, the episodic cost limit (``> 0``).

    Keyword Args:
        threshold: ``ρ`` (``> 0``, default 1): the fraction of ``D`` at which ``"episode"``
            starts the fallback, or the recent cost per episode at which ``"ledger"`` does.
        fallback: ``"uniform"`` (default) or ``"min_cost"``.
        critics: with ``fallback="min_cost"``, what evaluates the cost critics
            (:class:`~coxq_torchrl.modules.ExplorationCritics`: ``critic_quantiles`` and
            ``cvar_fraction``, as :class:`~coxq_torchrl.objectives.TQCCostLoss` has); held by
            reference, not as a submodule, so the shield has no parameters of its own.
        num_candidates: ``K``, uniform draws ranked by ``"min_cost"`` (default 32).
        trigger: ``"episode"`` (default) or ``"ledger"``.
        episode_threshold: with ``"ledger"``, ``ρ_e`` (``> 0``) of a per-episode cap on top of
            the ledger's tests; ``None`` (default) for none.
        episode_cost_key: the running episode cost (default ``"episode_cost"``; ``"episode"``
            and ``episode_threshold``).
        budget_left_key: what is left of the run's line (default ``"budget_left"``; ``"ledger"``).
        recent_cost_key: the run's recent cost per episode (default ``"recent_episode_cost"``;
            ``"ledger"``).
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

        >>> class SquareCost:
        ...     cvar_fraction = 1.0
        ...     def critic_quantiles(self, tensordict, action, *, signal):
        ...         return action.square().sum(-1, keepdim=True).expand(*action.shape[:-1], 2)[None]
        >>> shield = EpisodeBudgetShield(spec, 5.0, fallback="min_cost", critics=SquareCost(),
        ...                              num_candidates=256)
        >>> bool(shield(td)["action"][1].abs() < 0.05)  # the cheapest of 256 draws: near 0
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
        trigger: Literal["episode", "ledger"] = "episode",
        episode_threshold: float | None = None,
        episode_cost_key: NestedKey = "episode_cost",
        budget_left_key: NestedKey = "budget_left",
        recent_cost_key: NestedKey = "recent_episode_cost",
        action_key: NestedKey = "action",
        shielded_key: NestedKey = "shielded",
    ) -> None:
        super().__init__()
        self.episode_cost_limit, self.threshold = check_shield_options(
            episode_cost_limit, threshold, fallback, num_candidates, trigger, episode_threshold)
        self.episode_threshold = None if episode_threshold is None else float(episode_threshold)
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
        self.trigger = trigger
        self.episode_cost_key = episode_cost_key
        self.budget_left_key, self.recent_cost_key = budget_left_key, recent_cost_key
        self.action_key = action_key
        self.shielded_key = shielded_key
        keys = [episode_cost_key] if trigger == "episode" else [budget_left_key, recent_cost_key]
        if self.episode_threshold is not None:
            keys.append(episode_cost_key)
        self.in_keys = [*keys, action_key]
        self.out_keys = [action_key, shielded_key]

    @property
    def limit(self) -> float:
        """``ρ D``: the episode's running cost (``"episode"``) or the run's recent cost per
        episode (``"ledger"``) at which the fallback starts."""
        return self.threshold * self.episode_cost_limit

    def _uniform(self, action: torch.Tensor, *lead: int) -> torch.Tensor:
        low, high = self.low.to(action), self.high.to(action)
        noise = torch.rand(*lead, *action.shape, dtype=action.dtype, device=action.device)
        return low + (high - low) * noise

    @torch.no_grad()
    def _cheapest(self, tensordict: TensorDictBase, action: torch.Tensor) -> torch.Tensor:
        """Of ``K`` uniform draws per env, the one the cost critics rate lowest."""
        k = self.num_candidates
        draws = self._uniform(action, k)  # (K, *B, A)
        inputs = tensordict.expand(k, *tensordict.batch_size)
        q = self.critics.critic_quantiles(inputs, draws, signal="cost")  # (N, K, *B, M)
        best = cost_cvar(q, self.critics.cvar_fraction).argmin(0)  # (*B,)
        index = best.reshape(1, *best.shape, 1).expand(1, *action.shape)
        return draws.gather(0, index).squeeze(0)

    def _episode_spent(self, tensordict: TensorDictBase) -> torch.Tensor:
        spent = tensordict.get(self.episode_cost_key, None)
        if spent is None:
            raise KeyError(
                f"EpisodeBudgetShield needs the running episode cost "
                f"{self.episode_cost_key!r} in the policy's input; add "
                f"coxq_torchrl.transforms.EpisodeSum() to the env (coxq_torchrl.envs."
                f"make_env does), or set episode_cost_key."
            )
        return spent

    def _triggered(self, tensordict: TensorDictBase) -> torch.Tensor:
        if self.trigger == "episode":
            return self._episode_spent(tensordict) >= self.limit  # batch + (1,), like the cost
        left = tensordict.get(self.budget_left_key, None)
        recent = tensordict.get(self.recent_cost_key, None)
        if left is None or recent is None:
            missing = self.budget_left_key if left is None else self.recent_cost_key
            raise KeyError(
                f"EpisodeBudgetShield(trigger='ledger') needs {missing!r} in the policy's input; "
                f"add coxq_torchrl.transforms.CollectionBudgetLedger to the training env, or "
                f"use trigger='episode'."
            )
        triggered = (left <= 0) | (recent >= self.limit)
        if self.episode_threshold is not None:
            spent = self._episode_spent(tensordict)
            triggered = triggered | (spent >= self.episode_threshold * self.episode_cost_limit)
        return triggered

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        shielded = self._triggered(tensordict)
        if shielded.shape[-1:] != (1,):
            shielded = shielded.unsqueeze(-1)
        if shielded.any():
            action = tensordict.get(self.action_key)
            if self.fallback == "uniform":
                draw = self._uniform(action)
            else:
                draw = self._cheapest(tensordict, action)
            tensordict.set(self.action_key, torch.where(shielded, draw, action))
        tensordict.set(self.shielded_key, shielded)
        return tensordict
