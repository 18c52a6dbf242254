"""TQCCostLoss: reward and cost quantile critics with a CAL-style augmented-Lagrangian actor."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import ProbabilisticTensorDictSequential, TensorDictModule
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor
from torchrl.data import TensorSpec
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import TQCLoss
from torchrl.objectives.sac import compute_rsample_log_prob
from torchrl.objectives.utils import _vmap_func

from coxq_torchrl.objectives.bounds import cost_cvar, cvar_tail_size, reward_mean
from coxq_torchrl.objectives.quantile import quantile_huber_loss, truncated_pooled_atoms
from coxq_torchrl.objectives.stacked_mlp import stacked_mlp_plan
from coxq_torchrl.transforms.cost_signal import missing_cost_error

__all__ = ["TQCCostLoss", "SACLagLoss"]

Signal = Literal["reward", "cost"]


def _positive_int(name: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}.")
    return value


class TQCCostLoss(TQCLoss):
    r"""COX-Q's objective: TQC reward critics, TQC cost critics, SAC entropy and a multiplier.

    Implements docs/ALGORITHM.md ("Critics", "Actor, entropy, multiplier"), the objective of COX-Q
    (ICLR 2026, openreview EHs3tSukHC) built on TQC (Kuznetsov et al., 2020) and CAL's augmented
    Lagrangian (Wu et al., 2024). With ``N`` critics of ``M`` quantiles per signal:

    * **reward critics** ``Z_r``: the pooled, sorted atoms of the target critics at
      ``a' ~ π(·|s')`` minus the top ``k_r·N``; ``y = r + γ(1 − term)(atoms − α log π(a'|s'))``.
    * **cost critics** ``Z_c``: the same pool minus the *lowest* ``k_c·N`` atoms (so the cost is
      not under-estimated) and **no entropy term**: ``y = c + γ(1 − term)·atoms``.
    * both trained with the quantile Huber loss (κ = 1) of every quantile against every target
      atom, summed over critics, averaged over the batch.
    * **actor**: with ``ã ~ π(·|s)`` reparameterised and the buffer action ``a``,
      ``L_π = α log π(ã|s) − Q_r^mean(s,ã) + w·Q_c^CVaR(s,ã)``, the penalty weight
      ``w = sg(λ − min(c·(d − Q_c^CVaR(s,a)), λ)) = sg(max(0, λ + c·(Q_c^CVaR(s,a) − d)))``
      per sample (or from the batch-mean cost value).
    * **multiplier**: ``λ = exp(m)`` and ``L_λ = exp(m)·sg(d − mean Q_c^CVaR(s,a))`` (so λ grows
      while the estimated cost exceeds ``d``), or a linear ``λ`` clamped to ``[0, λ_max]``.
    * **entropy**: as TQC/SAC, ``L_α = −log α · sg(log π(ã|s) − |A|)``.

    Critics see detached parameters inside the actor loss, and the actor sees none of the critic
    losses, so all terms can be summed and stepped by separate optimisers (the script owns
    them, and the target update: ``SoftUpdate(loss, tau=...)`` finds both target ensembles).

    Required input entries (see :attr:`in_keys`): the actor's and critics' inputs at the root
    and under ``"next"``, ``"action"``, ``("next", "reward")``, ``("next", "cost")``,
    ``("next", "done")`` and ``("next", "terminated")``. A missing cost is a ``KeyError``.
    Termination stops bootstrapping; truncation does not.

    Outputs: ``loss_actor``, ``loss_qvalue``, ``loss_cost_qvalue``, ``loss_alpha``,
    ``loss_lagrangian`` and detached logging scalars ``alpha``, ``entropy``, ``lambda``,
    ``q_reward`` (mean reward Q at buffer actions), ``q_cost_cvar`` (cost CVaR at buffer
    actions), ``penalty_weight`` (mean ``w``).

    For the exploration module, :meth:`critic_quantiles` evaluates either ensemble with the
    loss's live (or target) parameters, and :attr:`multiplier`, :attr:`cost_limit`,
    :attr:`cvar_fraction` give the rest; the bounds themselves are
    :mod:`coxq_torchrl.objectives.bounds`.

    Args:
        actor_network: a ``ProbabilisticActor`` with a ``TanhNormal`` distribution.
        qvalue_network: reward critic, ``(obs, action) → M`` quantiles under
            ``"state_action_value"``; copied ``num_qvalue_nets`` times (re-initialised).
        cost_qvalue_network: cost critic, same contract; ``num_cost_qvalue_nets`` copies.

    Keyword Args:
        cost_limit: ``d``, the limit on the Q scale (``>= 0``); see
            :func:`~coxq_torchrl.objectives.bounds.episodic_to_q_limit`.
        num_qvalue_nets: reward critics ``N`` (default 5).
        num_cost_qvalue_nets: cost critics (default: ``num_qvalue_nets``).
        num_quantiles: quantiles per critic ``M`` (default 25); checked against what the
            critics output.
        top_quantiles_to_drop_per_net: ``k_r`` (default 2): ``k_r·N`` top pooled reward atoms
            are dropped.
        bottom_cost_quantiles_to_drop_per_net: ``k_c`` (default 5): ``k_c·N`` lowest pooled
            cost atoms are dropped.
        cvar_fraction: upper fraction of cost quantile slots in ``Q_c^CVaR`` (default 13/25).
        penalty_coef: CAL's convexity coefficient ``c`` (default 10).
        penalty_weight: ``"per_sample"`` (default) or ``"batch_mean"``.
        multiplier: ``"log"`` (default, ``λ = exp(m)``) or ``"linear"`` (clamped to
            ``[0, lambda_max]``).
        lambda_init: initial λ (default 1.0; ``> 0`` for ``"log"``, ``>= 0`` for ``"linear"``).
        lambda_max: upper clamp of the linear multiplier (default 100).
        log_lambda_min: lower clamp of ``m = log λ`` for ``"log"`` (default ``None``: none; the
            authors' driving code uses −7).
        cost_target_clamp: ``(lo, hi)``: clamp the bootstrapped cost atoms to ``[lo, hi]``
            before adding the step cost (default ``None``; the authors' driving code clamps to
            ``[0, 10]``).
        cost_target_action: ``"sample"`` (default: the same ``a' ~ π`` as the reward target) or
            ``"mean"`` (the deterministic ``tanh(μ(s'))``).
        kappa: Huber threshold κ (default 1).
        alpha_init, min_alpha, max_alpha, fixed_alpha, target_entropy, action_spec: entropy
            temperature, as in :class:`~torchrl.objectives.SACLoss`.
        separate_losses: exclude parameters shared with the actor from the critic losses.
        reduction: ``"mean"`` (default), ``"sum"`` or ``"none"``.
        deactivate_vmap: loop over critics instead of ``vmap`` (same values).

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> from torchrl.objectives import SoftUpdate
        >>> obs, act, m = 3, 2, 4
        >>> spec = Bounded(-1, 1, (act,))
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(nn.Sequential(nn.Linear(obs, 2 * act), NormalParamExtractor()),
        ...                      in_keys=["observation"], out_keys=["loc", "scale"]),
        ...     in_keys=["loc", "scale"], spec=spec, distribution_class=TanhNormal)
        >>> def critic():
        ...     return ValueOperator(MLP(in_features=obs + act, out_features=m, num_cells=[8]),
        ...                          in_keys=["observation", "action"])
        >>> loss = TQCCostLoss(actor, critic(), critic(), cost_limit=2.5, num_qvalue_nets=2,
        ...                    num_quantiles=m, top_quantiles_to_drop_per_net=1,
        ...                    bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5)
        >>> loss.make_value_estimator(gamma=0.99)
        >>> updater = SoftUpdate(loss, tau=0.005)
        >>> batch = TensorDict({
        ...     "observation": torch.randn(8, obs), "action": spec.rand((8,)),
        ...     "next": {"observation": torch.randn(8, obs), "reward": torch.randn(8, 1),
        ...              "cost": torch.ones(8, 1), "done": torch.zeros(8, 1, dtype=torch.bool),
        ...              "terminated": torch.zeros(8, 1, dtype=torch.bool)}}, batch_size=[8])
        >>> out = loss(batch)
        >>> sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        >>> sorted(k for k in out.keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_alpha', 'loss_cost_qvalue', 'loss_lagrangian', 'loss_qvalue']
    """

    @dataclass
    class _AcceptedKeys(TQCLoss._AcceptedKeys):
        """Tensordict keys of the loss; set with ``loss.set_keys(name=key)``.

        Adds to SAC/TQC's keys:

        Attributes:
            cost (NestedKey): the per-step cost under ``"next"``. Defaults to ``"cost"``.
        """

        cost: NestedKey = "cost"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    cost_qvalue_network: TensorDictModule
    cost_qvalue_network_params: TensorDictParams
    target_cost_qvalue_network_params: TensorDictParams

    # How the actor reduces the reward ensemble; SAC-Lag overrides it with the SAC minimum.
    _actor_reward_reduction: Literal["mean", "min"] = "mean"

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        cost_limit: float,
        num_qvalue_nets: int = 5,
        num_cost_qvalue_nets: int | None = None,
        num_quantiles: int = 25,
        top_quantiles_to_drop_per_net: int = 2,
        bottom_cost_quantiles_to_drop_per_net: int = 5,
        cvar_fraction: float = 13 / 25,
        penalty_coef: float = 10.0,
        penalty_weight: Literal["per_sample", "batch_mean"] = "per_sample",
        multiplier: Literal["log", "linear"] = "log",
        lambda_init: float = 1.0,
        lambda_max: float = 100.0,
        log_lambda_min: float | None = None,
        cost_target_clamp: tuple[float, float] | None = None,
        cost_target_action: Literal["sample", "mean"] = "sample",
        kappa: float = 1.0,
        alpha_init: float = 1.0,
        min_alpha: float | None = None,
        max_alpha: float | None = None,
        fixed_alpha: bool = False,
        target_entropy: Literal["auto"] | float = "auto",
        action_spec: TensorSpec | None = None,
        separate_losses: bool = False,
        reduction: Literal["mean", "sum", "none"] = "mean",
        deactivate_vmap: bool = False,
    ) -> None:
        num_qvalue_nets = _positive_int("num_qvalue_nets", num_qvalue_nets)
        if num_cost_qvalue_nets is None:
            num_cost_qvalue_nets = num_qvalue_nets
        num_cost_qvalue_nets = _positive_int("num_cost_qvalue_nets", num_cost_qvalue_nets)
        num_quantiles = _positive_int("num_quantiles", num_quantiles)
        _positive_int("top_quantiles_to_drop_per_net", top_quantiles_to_drop_per_net, 0)
        _positive_int(
            "bottom_cost_quantiles_to_drop_per_net", bottom_cost_quantiles_to_drop_per_net, 0
        )
        self._check_drop(
            "top_quantiles_to_drop_per_net",
            top_quantiles_to_drop_per_net * num_qvalue_nets,
            num_qvalue_nets,
            num_quantiles,
        )
        self._check_drop(
            "bottom_cost_quantiles_to_drop_per_net",
            bottom_cost_quantiles_to_drop_per_net * num_cost_qvalue_nets,
            num_cost_qvalue_nets,
            num_quantiles,
        )
        try:
            cvar_tail_size(num_quantiles, cvar_fraction)
        except ValueError as err:  # name the constructor's parameter, not the helper's
            raise ValueError(f"cvar_fraction must be in (0, 1], got {cvar_fraction!r}.") from err
        if not (isinstance(cost_limit, (int, float)) and math.isfinite(cost_limit)):
            raise ValueError(f"cost_limit must be a finite number >= 0, got {cost_limit!r}.")
        if cost_limit < 0:
            raise ValueError(
                f"cost_limit must be >= 0 (it is a limit on expected discounted cost), got "
                f"{cost_limit!r}."
            )
        if not penalty_coef >= 0:
            raise ValueError(f"penalty_coef must be >= 0, got {penalty_coef!r}.")
        if penalty_weight not in ("per_sample", "batch_mean"):
            raise ValueError(
                f"penalty_weight must be 'per_sample' or 'batch_mean', got {penalty_weight!r}."
            )
        if multiplier not in ("log", "linear"):
            raise ValueError(f"multiplier must be 'log' or 'linear', got {multiplier!r}.")
        if multiplier == "log" and not lambda_init > 0:
            raise ValueError(
                f"lambda_init must be > 0 with multiplier='log' (λ = exp(m)), got "
                f"{lambda_init!r}; use multiplier='linear' for λ = 0."
            )
        if multiplier == "linear" and not 0 <= lambda_init <= lambda_max:
            raise ValueError(
                f"lambda_init must be in [0, lambda_max={lambda_max}] with "
                f"multiplier='linear', got {lambda_init!r}."
            )
        if cost_target_action not in ("sample", "mean"):
            raise ValueError(
                f"cost_target_action must be 'sample' or 'mean', got {cost_target_action!r}."
            )
        if not kappa > 0:
            raise ValueError(f"kappa must be > 0, got {kappa!r}.")
        if log_lambda_min is not None and not (
            isinstance(log_lambda_min, (int, float)) and math.isfinite(log_lambda_min)
        ):
            raise ValueError(
                f"log_lambda_min must be None or a finite number, got {log_lambda_min!r}."
            )
        if (
            log_lambda_min is not None
            and multiplier == "log"
            and math.log(lambda_init) < log_lambda_min
        ):
            raise ValueError(
                f"lambda_init={lambda_init!r} is below exp(log_lambda_min={log_lambda_min!r})."
            )
        if cost_target_clamp is not None:
            ok = (
                isinstance(cost_target_clamp, (tuple, list))
                and len(cost_target_clamp) == 2
                and all(isinstance(x, (int, float)) and math.isfinite(x) for x in cost_target_clamp)
                and cost_target_clamp[0] <= cost_target_clamp[1]
            )
            if not ok:
                raise ValueError(
                    f"cost_target_clamp must be None or a pair (lo, hi) with lo <= hi, got "
                    f"{cost_target_clamp!r}."
                )
            cost_target_clamp = (float(cost_target_clamp[0]), float(cost_target_clamp[1]))
        if reduction not in ("mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")

        super().__init__(
            actor_network,
            qvalue_network,
            num_qvalue_nets=num_qvalue_nets,
            top_quantiles_to_drop_per_net=top_quantiles_to_drop_per_net,
            alpha_init=alpha_init,
            min_alpha=min_alpha,
            max_alpha=max_alpha,
            action_spec=action_spec,
            fixed_alpha=fixed_alpha,
            target_entropy=target_entropy,
            delay_qvalue=True,
            separate_losses=separate_losses,
            reduction=reduction,
            deactivate_vmap=deactivate_vmap,
            use_prioritized_weights=False,
            scalar_output_mode="exclude" if reduction == "none" else None,
        )
        self.convert_to_functional(
            cost_qvalue_network,
            "cost_qvalue_network",
            num_cost_qvalue_nets,
            create_target_params=True,
            compare_against=list(actor_network.parameters()) if separate_losses else None,
        )
        self._vmap_cost_qnetworkN0 = _vmap_func(
            self.cost_qvalue_network,
            (None, 0),
            randomness=self.vmap_randomness,
            pseudo_vmap=self.deactivate_vmap,
        )
        self.num_cost_qvalue_nets = num_cost_qvalue_nets
        # Standard MLP critics skip vmap's per-call overhead (same function; see stacked_mlp).
        self._plans = {
            "reward": None
            if deactivate_vmap
            else stacked_mlp_plan(self.qvalue_network, self.qvalue_network_params),
            "cost": None
            if deactivate_vmap
            else stacked_mlp_plan(self.cost_qvalue_network, self.cost_qvalue_network_params),
        }
        self._set_in_keys()
        self.num_quantiles = num_quantiles
        self.bottom_cost_quantiles_to_drop_per_net = bottom_cost_quantiles_to_drop_per_net
        self._reward_drop = top_quantiles_to_drop_per_net * num_qvalue_nets
        self._cost_drop = bottom_cost_quantiles_to_drop_per_net * num_cost_qvalue_nets
        self.cvar_fraction = float(cvar_fraction)
        self.penalty_coef = float(penalty_coef)
        self.penalty_weight = penalty_weight
        self.multiplier_type = multiplier
        self.cost_target_action = cost_target_action
        self.log_lambda_min = None if log_lambda_min is None else float(log_lambda_min)
        self.cost_target_clamp = cost_target_clamp
        self.kappa = float(kappa)
        self.critic_loss_type: Literal["quantile_huber", "mse"] = "quantile_huber"
        device = self.log_alpha.device
        self.register_buffer("_cost_limit", torch.tensor(float(cost_limit), device=device))
        self.register_buffer("lambda_max", torch.tensor(float(lambda_max), device=device))
        if multiplier == "log":
            init = math.log(lambda_init)
        else:
            init = float(lambda_init)
        # One parameter whose meaning depends on `multiplier_type`: log λ or λ itself.
        self.lagrange_param = torch.nn.Parameter(torch.tensor(init, device=device))

    # vmap'd critics are closures, which pickle cannot carry to collector worker processes;
    # they are rebuilt from the (picklable) modules on arrival.
    _VMAP_ATTRS = ("_vmap_qnetworkN0", "_vmap_qnetwork00", "_vmap_cost_qnetworkN0")

    def __getstate__(self) -> dict:
        state = dict(super().__getstate__())
        for name in self._VMAP_ATTRS:
            state.pop(name, None)
        state.pop("_cache", None)
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._make_vmap()
        self._vmap_cost_qnetworkN0 = _vmap_func(
            self.cost_qvalue_network,
            (None, 0),
            randomness=self.vmap_randomness,
            pseudo_vmap=self.deactivate_vmap,
        )

    @staticmethod
    def _check_drop(name: str, total: int, nets: int, quantiles: int) -> None:
        if total >= nets * quantiles:
            raise ValueError(
                f"{name} x nets = {total} drops every one of the {nets} x {quantiles} = "
                f"{nets * quantiles} pooled atoms; at least one must remain."
            )

    # ---------------------------------------------------------------- public API
    @property
    def cost_limit(self) -> Tensor:
        """``d``, the cost limit on the Q scale (a 0-dim buffer)."""
        return self._cost_limit

    @property
    def multiplier(self) -> Tensor:
        """The current Lagrange multiplier λ (detached, 0-dim)."""
        with torch.no_grad():
            if self.multiplier_type == "log":
                return self.lagrange_param.exp()
            # Projected when read, as SACLoss clamps log α when it is read.
            self.project_multiplier_()
            return self.lagrange_param.detach().clone()

    def project_multiplier_(self) -> None:
        """Clamp a linear λ onto ``[0, lambda_max]`` in place (log form: ``m >= log_lambda_min``).

        Call it after the multiplier's optimiser step; reading :attr:`multiplier` also does.
        """
        with torch.no_grad():
            if self.multiplier_type == "linear":
                self.lagrange_param.clamp_(0.0, self.lambda_max)
            elif self.log_lambda_min is not None:
                self.lagrange_param.clamp_(min=self.log_lambda_min)

    def critic_quantiles(
        self,
        tensordict: TensorDictBase,
        action: Tensor | None = None,
        *,
        signal: Signal,
        params: Literal["online", "target"] = "online",
        detach_params: bool = True,
    ) -> Tensor:
        """Quantiles of one critic ensemble, shape ``(N, *B, M)``, with the loss's parameters.

        Args:
            tensordict: holds the critic's non-action inputs (e.g. ``"observation"``).
            action: the action to evaluate; defaults to the tensordict's action entry.
            signal: ``"reward"`` or ``"cost"``.
            params: ``"online"`` (live parameters) or ``"target"``.
            detach_params: cut the graph to the parameters (gradients still flow to
                ``action``, which is what the exploration module differentiates).
        """
        if signal not in ("reward", "cost"):
            raise ValueError(f"signal must be 'reward' or 'cost', got {signal!r}.")
        if params not in ("online", "target"):
            raise ValueError(f"params must be 'online' or 'target', got {params!r}.")
        network = self.qvalue_network if signal == "reward" else self.cost_qvalue_network
        td = tensordict.select(*network.in_keys, strict=False)
        if action is not None:
            td.set(self.tensor_keys.action, action)
        prefix = "" if params == "online" else "target_"
        name = "qvalue_network" if signal == "reward" else "cost_qvalue_network"
        p = getattr(self, f"{prefix}{name}_params")
        plan = self._plans[signal]
        if plan is not None:
            return self._check_quantiles(plan(td, p, detach=detach_params), td, signal)
        if detach_params:
            p = p.detach()
        return self._quantiles(td, p, signal)

    # ---------------------------------------------------------------- keys
    def _set_in_keys(self) -> None:
        super()._set_in_keys()
        # Flatten ("next", ("agent", "cost")) into ("next", "agent", "cost").
        keys = {unravel_key(k) for k in self._in_keys}
        keys.add(unravel_key(("next", self.tensor_keys.cost)))
        # SACLoss's constructor sets keys before the cost critic exists.
        if "cost_qvalue_network" in self._modules:
            keys.update(unravel_key(k) for k in self.cost_qvalue_network.in_keys)
        self._in_keys = sorted(keys, key=str)

    @property
    def out_keys(self) -> list[str]:
        if self._out_keys is None:
            self._out_keys = [
                "loss_actor",
                "loss_qvalue",
                "loss_cost_qvalue",
                "loss_alpha",
                "loss_lagrangian",
                "alpha",
                "entropy",
                "lambda",
                "q_reward",
                "q_cost_cvar",
                "penalty_weight",
            ]
        return self._out_keys

    @out_keys.setter
    def out_keys(self, values) -> None:
        self._out_keys = values

    # ---------------------------------------------------------------- pieces
    def _quantiles(self, td: TensorDictBase, params, signal: Signal) -> Tensor:
        plan = self._plans[signal]
        if plan is not None:
            q = plan(td, params)
        else:
            vmapped = (
                self._vmap_qnetworkN0 if signal == "reward" else self._vmap_cost_qnetworkN0
            )
            q = vmapped(td, params).get(self.tensor_keys.state_action_value)
        return self._check_quantiles(q, td, signal)

    def _check_quantiles(self, q: Tensor, td: TensorDictBase, signal: Signal) -> Tensor:
        expected = (*td.batch_size, self.num_quantiles)
        if q.shape[1:] != expected:
            raise ValueError(
                f"the {signal} critic outputs shape {tuple(q.shape[1:])} per network but the "
                f"loss expects {expected} (batch {tuple(td.batch_size)}, "
                f"num_quantiles={self.num_quantiles}); set num_quantiles to the critic's "
                f"output size."
            )
        return q

    def _critic_loss(self, pred_NBM: Tensor, target_BK: Tensor) -> Tensor:
        if self.critic_loss_type == "mse":
            # One quantile against one atom: the SAC mean-squared TD error.
            return (target_BK.unsqueeze(0) - pred_NBM).pow(2).mean(dim=(-1,))
        return quantile_huber_loss(pred_NBM, target_BK, self.kappa, targets_sorted=True)

    def _reduce(self, loss: Tensor) -> Tensor:
        if self.reduction == "mean":
            return loss.mean()
        if self.reduction == "sum":
            return loss.sum()
        return loss

    def _bootstrap(self, next_td: TensorDictBase, tensordict: TensorDictBase) -> Tensor:
        """``γ^steps · (1 − terminated)``, shaped ``(*B, 1)``: truncation still bootstraps."""
        gamma = self.value_estimator.gamma
        terminated = next_td.get(self.tensor_keys.terminated)
        steps = tensordict.get(self.value_estimator.tensor_keys.steps_to_next_obs, None)
        discount = gamma if steps is None else gamma ** steps.to(gamma.dtype)
        return discount * (~terminated).to(gamma.dtype)

    def _reward_and_cost(self, next_td: TensorDictBase) -> tuple[Tensor, Tensor]:
        """The step's reward and cost; a missing or misshaped cost is an error, never zero."""
        cost_key = self.tensor_keys.cost
        cost = next_td.get(cost_key, None)
        if cost is None:
            raise missing_cost_error(("next", cost_key), "the loss's input tensordict")
        reward = next_td.get(self.tensor_keys.reward)
        if cost.shape != reward.shape:
            raise ValueError(
                f"('next', {cost_key!r}) has shape {tuple(cost.shape)} but the reward has "
                f"{tuple(reward.shape)}; the cost must be shaped like the reward (see "
                f"coxq_torchrl.transforms.CostSignal)."
            )
        return reward, cost

    def _next_action(self, next_td: TensorDictBase):
        """``(dist, a', log π(a'|s'))`` from the online actor at ``s'`` (call under no_grad)."""
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.to_module(self.actor_network),
        ):
            dist = self.actor_network.get_dist(next_td)
            next_action, next_log_prob = compute_rsample_log_prob(dist)
        return dist, next_action, next_log_prob

    def _targets(self, tensordict: TensorDictBase) -> tuple[Tensor, Tensor]:
        """Reward and cost TD targets, shapes ``(*B, K_r)`` and ``(*B, K_c)``, sorted."""
        next_td = tensordict.get("next")
        reward, cost = self._reward_and_cost(next_td)
        with torch.no_grad():
            dist, next_action, next_log_prob = self._next_action(next_td)
            mean_action = None
            if self.cost_target_action == "mean":
                mean_action = dist.deterministic_sample
            actor_in = next_td.select(*self.qvalue_network.in_keys, strict=False)
            q_r = self._quantiles(
                actor_in.set(self.tensor_keys.action, next_action),
                self.target_qvalue_network_params,
                "reward",
            )
            cost_in = next_td.select(*self.cost_qvalue_network.in_keys, strict=False)
            cost_in.set(
                self.tensor_keys.action, next_action if mean_action is None else mean_action
            )
            q_c = self._quantiles(cost_in, self.target_cost_qvalue_network_params, "cost")
            atoms_r = truncated_pooled_atoms(q_r, self._reward_drop, "top")
            atoms_c = truncated_pooled_atoms(q_c, self._cost_drop, "bottom")
            if self.cost_target_clamp is not None:
                # Clamping keeps the atoms sorted (a monotone map).
                atoms_c = atoms_c.clamp(*self.cost_target_clamp)
            # log π is one number per sample, so subtracting it keeps the atoms sorted.
            next_value_r = atoms_r - self._alpha * next_log_prob.unsqueeze(-1)
            bootstrap = self._bootstrap(next_td, tensordict)
            target_r = reward + bootstrap * next_value_r
            target_c = cost + bootstrap * atoms_c
        return target_r, target_c

    def _penalty_weight(self, q_cost_buffer: Tensor, lam: Tensor) -> Tensor:
        """``max(0, λ + c·(Q_c^CVaR(s, a) − d))``, per sample or from the batch mean (detached)."""
        q = q_cost_buffer if self.penalty_weight == "per_sample" else q_cost_buffer.mean()
        weight = (lam + self.penalty_coef * (q - self._cost_limit)).clamp_min(0.0)
        return weight.expand_as(q_cost_buffer).detach()

    def _lagrangian_loss(self, q_cost_buffer: Tensor) -> Tensor:
        slack = (self._cost_limit - q_cost_buffer).detach()
        if self.multiplier_type == "log":
            return self.lagrange_param.exp() * slack
        # Linear λ: the gradient is the slack even at the clamp; `multiplier` projects the value.
        return self.lagrange_param * slack

    # ------------------------------------------------ TQCLoss's per-term methods
    # TQCLoss's public per-term methods know nothing of the cost: an actor loss without the
    # penalty, a target without the cost critics. Inherited as they are they would silently
    # train an unconstrained agent, so they refuse and point at ``forward``.
    def _no_cost_aware_term(self, name: str):
        raise NotImplementedError(
            f"{type(self).__name__}.{name}() is TQCLoss's reward-only term, which ignores the "
            f"cost (no penalty, no cost critics); call the loss itself, loss(tensordict), which "
            f"returns every term (loss_actor with the penalty, loss_qvalue, loss_cost_qvalue, "
            f"loss_alpha, loss_lagrangian) from one forward pass."
        )

    def actor_loss(self, tensordict: TensorDictBase):  # noqa: D102 (see _no_cost_aware_term)
        self._no_cost_aware_term("actor_loss")

    def compute_target(self, tensordict: TensorDictBase):  # noqa: D102
        self._no_cost_aware_term("compute_target")

    def qvalue_v2_loss(self, tensordict: TensorDictBase):  # noqa: D102
        self._no_cost_aware_term("qvalue_v2_loss")

    # ---------------------------------------------------------------- forward
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """All five losses and the logging scalars for one batch (the input is not modified)."""
        tensordict = tensordict.copy()  # shallow: our `set`s below never reach the caller
        target_r, target_c = self._targets(tensordict)

        # Critic losses at the buffer actions (live parameters).
        q_r = self._quantiles(
            tensordict.select(*self.qvalue_network.in_keys, strict=False),
            self.qvalue_network_params,
            "reward",
        )
        q_c = self._quantiles(
            tensordict.select(*self.cost_qvalue_network.in_keys, strict=False),
            self.cost_qvalue_network_params,
            "cost",
        )
        loss_qvalue = self._critic_loss(q_r, target_r).sum(0)
        loss_cost_qvalue = self._critic_loss(q_c, target_c).sum(0)
        q_cost_buffer = cost_cvar(q_c.detach(), self.cvar_fraction)

        # Actor: fresh reparameterised action, critics with detached parameters.
        with (
            set_exploration_type(ExplorationType.RANDOM),
            self.actor_network_params.to_module(self.actor_network),
        ):
            dist = self.actor_network.get_dist(tensordict)
            new_action, log_prob = compute_rsample_log_prob(dist)
        q_r_pi = self.critic_quantiles(tensordict, new_action, signal="reward")
        q_c_pi = self.critic_quantiles(tensordict, new_action, signal="cost")
        if self._actor_reward_reduction == "min":
            value_r = q_r_pi.mean(-1).min(0).values
        else:
            value_r = reward_mean(q_r_pi)
        value_c = cost_cvar(q_c_pi, self.cvar_fraction)
        lam = self.multiplier
        weight = self._penalty_weight(q_cost_buffer, lam)
        if log_prob.shape != value_r.shape:
            raise ValueError(
                f"actor log-prob shape {tuple(log_prob.shape)} does not match the critic "
                f"value shape {tuple(value_r.shape)}; the critics must output "
                f"(*batch, num_quantiles)."
            )
        alpha = self._alpha
        loss_actor = alpha * log_prob - value_r + weight * value_c
        loss_alpha = self._alpha_loss(log_prob.detach())
        loss_lagrangian = self._lagrangian_loss(q_cost_buffer)

        out = {
            "loss_actor": self._reduce(loss_actor),
            "loss_qvalue": self._reduce(loss_qvalue),
            "loss_cost_qvalue": self._reduce(loss_cost_qvalue),
            "loss_alpha": self._reduce(loss_alpha),
            "loss_lagrangian": self._reduce(loss_lagrangian),
        }
        if self.reduction == "none":
            return TensorDict(out, batch_size=tensordict.batch_size)
        out.update(
            alpha=alpha.detach(),
            entropy=-log_prob.detach().mean(),
            **{"lambda": lam},
            q_reward=reward_mean(q_r.detach()).mean(),
            q_cost_cvar=q_cost_buffer.mean(),
            penalty_weight=weight.mean(),
        )
        return TensorDict(out, batch_size=[])


class SACLagLoss(TQCCostLoss):
    """SAC-Lag: two point critics per signal, mean-squared TD error, the same Lagrangian actor.

    The baseline of docs/ALGORITHM.md ("Critics") built from :class:`TQCCostLoss`'s parts: each
    critic outputs one value (``num_quantiles=1``), the reward target is the minimum of the two
    target critics (clipped double-Q: drop the top pooled atom), the cost target their maximum
    (drop the bottom one, pessimistic), the critics regress it with a squared error, and the
    actor uses the SAC minimum of the two reward critics plus the same rectified penalty on
    the (mean) cost critic. A thin subclass rather than a configuration because SAC's
    one-of-two truncation is not a whole number of atoms per critic.

    Args:
        actor_network, qvalue_network, cost_qvalue_network: as :class:`TQCCostLoss`; the
            critics output a trailing dim of 1.

    Keyword Args:
        cost_limit: ``d`` on the Q scale. Other keyword arguments are those of
            :class:`TQCCostLoss` except the critic-shape ones, which are fixed.

    Examples:
        >>> import torch
        >>> from torch import nn
        >>> from tensordict.nn import NormalParamExtractor, TensorDictModule
        >>> from torchrl.data import Bounded
        >>> from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
        >>> actor = ProbabilisticActor(
        ...     TensorDictModule(nn.Sequential(nn.Linear(3, 4), NormalParamExtractor()),
        ...                      in_keys=["observation"], out_keys=["loc", "scale"]),
        ...     in_keys=["loc", "scale"], spec=Bounded(-1, 1, (2,)), distribution_class=TanhNormal)
        >>> critic = lambda: ValueOperator(MLP(in_features=5, out_features=1, num_cells=[8]),
        ...                                in_keys=["observation", "action"])
        >>> loss = SACLagLoss(actor, critic(), critic(), cost_limit=2.5)
        >>> loss.num_qvalue_nets, loss.num_quantiles, loss.critic_loss_type
        (2, 1, 'mse')
    """

    _actor_reward_reduction = "min"

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        qvalue_network: TensorDictModule,
        cost_qvalue_network: TensorDictModule,
        *,
        cost_limit: float,
        **kwargs,
    ) -> None:
        fixed = {
            "num_qvalue_nets",
            "num_cost_qvalue_nets",
            "num_quantiles",
            "top_quantiles_to_drop_per_net",
            "bottom_cost_quantiles_to_drop_per_net",
            "cvar_fraction",
            "kappa",
        }
        bad = sorted(fixed.intersection(kwargs))
        if bad:
            raise ValueError(
                f"SACLagLoss fixes {bad} (two point critics per signal); use TQCCostLoss to "
                f"choose them."
            )
        super().__init__(
            actor_network,
            qvalue_network,
            cost_qvalue_network,
            cost_limit=cost_limit,
            num_qvalue_nets=2,
            num_quantiles=1,
            top_quantiles_to_drop_per_net=0,
            bottom_cost_quantiles_to_drop_per_net=0,
            cvar_fraction=1.0,
            **kwargs,
        )
        # Min / max of the two target critics: one of the two pooled atoms is dropped.
        self._reward_drop = 1
        self._cost_drop = 1
        self.critic_loss_type = "mse"
