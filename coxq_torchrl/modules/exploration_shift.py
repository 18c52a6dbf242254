"""The shift of COX exploration: the bounds' gradients at ``μ_T``, δ, the direction and step.

Steps 1-5 of :class:`~coxq_torchrl.modules.COXExplorationModule` (docs/ALGORITHM.md,
"Exploration"; COX-Q Lemmas 1 and 2). The three gradients ``∇_u Q_r^UB``, ``−∇_u Q_c^LB`` and
``∇_u Q_c^mean`` come by hand (the bounds' closed-form gradients w.r.t. the quantiles, pulled
back through the library's ReLU-MLP critics by
:class:`~coxq_torchrl.modules.ensemble_vjp.EnsembleVJP`) or, for any other critics, by autograd
through ``critic_quantiles``; both give the same gradients to rounding.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from coxq_torchrl.modules.critic_source import ExplorationCritics
from coxq_torchrl.modules.ensemble_vjp import EnsembleVJP
from coxq_torchrl.modules.geometry import (
    _adaptive_step_and_norm,
    policy_mgda,
    shift_loc,
    sigma_norm,
)
from coxq_torchrl.modules.squash import TanhSquash
from coxq_torchrl.objectives.bounds import (
    cost_cvar,
    cost_lower_bound,
    cost_lower_bound_grad,
    cost_mean,
    cost_mean_grad,
    cost_tail_mean,
    reward_upper_bound,
    reward_upper_bound_grad,
)
from coxq_torchrl.objectives.stacked_mlp import stacked_mlp_plan
from coxq_torchrl.objectives.tqc_cost import TQCCostLoss

__all__ = ["ExplorationShift", "ensemble_vjps"]


class ExplorationShift:
    """The shift computation of :class:`~coxq_torchrl.modules.COXExplorationModule`.

    A mixin: it reads the settings that the module's constructor validates and stores (the
    attributes annotated below), so that they stay the module's own public attributes and
    nothing is copied; it holds no state of its own.
    """

    loss: ExplorationCritics
    mode: str
    delta: float
    beta_r: float
    beta_c: float
    penalty_coef: float
    mgda: str
    rising_step: str
    rectify: str
    cap_bound: str
    cap_limit: float | None
    reward_ub_spread: str
    reward_ub_fraction: float
    cost_lb_tail: str
    cost_lb_fraction: float
    delta_key: NestedKey
    action_key: NestedKey
    _correction: int
    _squash: TanhSquash
    _vjps: tuple[EnsembleVJP, EnsembleVJP] | None

    def _shift(
        self, tensordict: TensorDictBase, loc: Tensor, scale: Tensor
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """``(μ_E, diagnostics)`` for ``μ_T = loc`` and ``σ = scale`` (steps 1-5)."""
        with torch.no_grad():
            var = scale**2
            direction, eta, violated, mgda, norm = self._direction_and_step(tensordict, loc, var)
            shifted = shift_loc(loc, direction, var, eta)
            diagnostics = {
                "eta": eta.unsqueeze(-1),
                "cap_violated": violated.unsqueeze(-1),
                "mgda_active": mgda.unsqueeze(-1),
                "shift_norm": (eta * norm).unsqueeze(-1),  # ‖η Σ v‖_{Σ⁻¹} = η ‖v‖_Σ
            }
        return shifted, diagnostics

    def _delta(self, tensordict: TensorDictBase, like: Tensor) -> Tensor:
        delta = tensordict.get(self.delta_key, None)
        if delta is None:
            return torch.full_like(like, self.delta)
        return delta.reshape(like.shape).to(like.dtype)

    def _bound_gradients(
        self, tensordict: TensorDictBase, loc: Tensor
    ) -> tuple[Sequence[Tensor], Tensor]:
        """``(grads, q_c)``: ``[∇_u Q_r^UB, −∇_u Q_c^LB(, ∇_u Q_c^mean)]`` (the last only in
        mode ``"cox"``) at ``u = μ_T``, each shaped like ``loc``, and the cost quantiles."""
        if self._vjps is not None:
            return self._bound_gradients_by_hand(tensordict, loc)
        loss = self.loss
        batch = tensordict.batch_size
        copies = 3 if self.mode == "cox" else 2
        with torch.enable_grad():  # collectors run the policy under no_grad
            # One leaf per gradient (∇Q_r^UB, −∇Q_c^LB, ∇Q_c^mean): the three bounds are
            # evaluated on separate copies of u, so a single backward pass returns all three.
            u = loc.unsqueeze(0).expand(copies, *loc.shape).clone().requires_grad_(True)
            action = self._squash(u)
            q_r = loss.critic_quantiles(tensordict, action[0], signal="reward")
            obs = tensordict.exclude(self.action_key).expand(copies - 1, *batch)
            q_c = loss.critic_quantiles(obs, action[1:], signal="cost")  # N, copies-1, *B, M
            upper = reward_upper_bound(
                q_r, self.beta_r, correction=self._correction, spread=self.reward_ub_spread,
                fraction=self.reward_ub_fraction,
            )
            lower = cost_lower_bound(
                q_c[:, 0], self.cost_lb_fraction, self.beta_c, correction=self._correction,
                tail=self.cost_lb_tail,
            )
            objective = upper.sum() - lower.sum()
            if self.mode == "cox":
                objective = objective + cost_mean(q_c[:, 1]).sum()
            (grads,) = torch.autograd.grad(objective, u)
        return grads, q_c[:, 0].detach()

    def _bound_gradients_by_hand(
        self, tensordict: TensorDictBase, loc: Tensor
    ) -> tuple[Sequence[Tensor], Tensor]:
        """:meth:`_bound_gradients` without autograd: the bounds' gradients w.r.t. the
        quantiles in closed form, pulled back through the critics by :class:`EnsembleVJP`
        (one batched backward for the cost ensemble's two cotangents) and ``d tanh``."""
        loss = self.loss
        vjp_r, vjp_c = self._vjps
        with torch.no_grad():
            action, slope = self._squash.with_grad(loc)
            # Each ensemble's backward right after its forward, while its weights (1.3 MB of
            # 256x256 layers for 5 critics) are still in cache.
            q_r, cache = vjp_r.forward(tensordict, action, loss.qvalue_network_params)
            self._check_num_quantiles(q_r, "reward")
            ct_r = reward_upper_bound_grad(
                q_r, self.beta_r, correction=self._correction, spread=self.reward_ub_spread,
                fraction=self.reward_ub_fraction,
            )
            g_r = vjp_r.backward(cache, ct_r.unsqueeze(1))
            q_c, cache = vjp_c.forward(tensordict, action, loss.cost_qvalue_network_params)
            self._check_num_quantiles(q_c, "cost")
            ct_c = -cost_lower_bound_grad(
                q_c, self.cost_lb_fraction, self.beta_c, correction=self._correction,
                tail=self.cost_lb_tail,
            )
            if self.mode == "cox":
                ct_c = torch.stack([ct_c, cost_mean_grad(q_c)], dim=1)
            else:
                ct_c = ct_c.unsqueeze(1)
            g_c = vjp_c.backward(cache, ct_c)
            return (g_r[0] * slope, *(g_c * slope)), q_c

    def _check_num_quantiles(self, q: Tensor, signal: str) -> None:
        if q.shape[-1] != self.loss.num_quantiles:
            raise ValueError(
                f"the {signal} critic outputs {q.shape[-1]} quantiles but the loss expects "
                f"num_quantiles={self.loss.num_quantiles}."
            )

    def _direction_and_step(
        self, tensordict: TensorDictBase, loc: Tensor, var: Tensor
    ) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        """``(v, η, cap violated, MGDA changed v, ‖v‖_Σ)`` per sample (steps 1-4 above)."""
        loss = self.loss
        grads, q_c0 = self._bound_gradients(tensordict, loc)
        with torch.no_grad():
            g_r, g_c = grads[0], grads[1]
            lam = loss.multiplier
            delta = self._delta(tensordict, g_r[..., 0])
            if self.mode == "optimistic":
                # ORAC: the actor's own penalty weight max(0, λ + c(Q_c − d)), with Q_c over
                # the slots of Q_c^LB, and the full KL step.
                value = cost_tail_mean(q_c0, self.cost_lb_fraction, self.cost_lb_tail)
                excess = value - loss.cost_limit
                w = (lam + self.penalty_coef * excess).clamp_min(0.0)
                direction = g_r + w.unsqueeze(-1) * g_c
                norm = sigma_norm(direction, var)
                eta = torch.where(norm > 0, delta / norm.clamp_min(1e-30), torch.zeros_like(norm))
                violated = excess >= 0
                return direction, eta, violated, torch.zeros_like(violated), norm
            cvar = cost_cvar(q_c0, loss.cvar_fraction)
            excess = cvar - loss.cost_limit
            if self.rectify == "cap":
                weight = lam + self.penalty_coef * excess.clamp_min(0.0)
            else:
                weight = (lam + self.penalty_coef * excess).clamp_min(0.0)
            # The cap and Lemma 2's slack: Q_c^CVaR (or Q_c^mean) against d (or cap_limit).
            cap_value = cvar if self.cap_bound == "cvar" else cost_mean(q_c0)
            cap_limit = loss.cost_limit if self.cap_limit is None else self.cap_limit
            slack = cap_limit - cap_value
            violated = slack <= 0
            direction = g_r + weight.unsqueeze(-1) * g_c
            changed = torch.zeros_like(violated)
            projects = violated if self.mgda == "violated" else torch.ones_like(violated)
            # On the CPU, collection runs eagerly, so skipping the projection when no state is
            # over the cap is worth the host sync; elsewhere (and in a CUDA graph) no sync.
            if self.mgda == "always" or loc.device.type != "cpu" or bool(violated.any()):
                projected, changed = policy_mgda(g_r, g_c, weight, var)
                direction = torch.where(projects.unsqueeze(-1), projected, direction)
            eta, norm = _adaptive_step_and_norm(
                direction, grads[2], var, slack, delta, self.rising_step == "zero"
            )
        return direction, eta, violated, projects & changed, norm


def ensemble_vjps(loss: ExplorationCritics) -> tuple[EnsembleVJP, EnsembleVJP] | None:
    """Hand-written VJPs of the loss's two critic ensembles, or ``None`` (then autograd)."""
    if not isinstance(loss, TQCCostLoss) or loss.deactivate_vmap:
        return None
    action_key = loss.tensor_keys.action
    vjps = tuple(
        EnsembleVJP.from_plan(stacked_mlp_plan(network, params), action_key)
        for network, params in (
            (loss.qvalue_network, loss.qvalue_network_params),
            (loss.cost_qvalue_network, loss.cost_qvalue_network_params),
        )
    )
    return None if None in vjps else vjps
