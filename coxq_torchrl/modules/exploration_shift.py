"""The shift of COX exploration: the bounds' gradients at ``μ_T``, δ, the direction and step.

Steps 1-5 of :class:`~coxq_torchrl.modules.COXExplorationModule` (docs/ALGORITHM.md,
"Exploration"; COX-Q Lemmas 1 and 2). The three gradients ``∇_u Q_r^UB``, ``−∇_u Q_c^LB`` and
``∇_u Q_c^mean`` come by hand (the bounds' closed-form gradients w.r.t. the quantiles, pulled
back through the library's ReLU-MLP critics by
:class:`~coxq_torchrl.kernels.EnsembleVJP`, where the critics' owner exposes them through
:class:`~coxq_torchrl.modules.ExplorationCriticEnsembles`) or, for any other critics, by
autograd through ``critic_quantiles`` (also with the kernels switched off,
:func:`coxq_torchrl.kernels.set_enabled`); both give the same gradients to rounding.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor

from coxq_torchrl.functional.bounds import (
    bound_cotangents,
    cost_cvar,
    cost_lower_bound,
    cost_mean,
    cost_mean_grad,
    cost_tail_mean,
    reward_upper_bound,
)
from coxq_torchrl.functional.geometry import lemma2_step_and_norm, project_to_cone
from coxq_torchrl.kernels.ensemble_vjp import EnsembleVJP
from coxq_torchrl.kernels.stacked_mlp import stacked_mlp_plan
from coxq_torchrl.kernels.switch import enabled as kernels_enabled
from coxq_torchrl.modules.critic_source import ExplorationCriticEnsembles, ExplorationCritics
from coxq_torchrl.modules.squash import TanhSquash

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
    _cotangent_constants: dict
    _compiled: object | None  # the compiled _hand_kernel, or None (eager)

    def _shift(
        self, tensordict: TensorDictBase, loc: Tensor, scale: Tensor
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """``(μ_E, diagnostics)`` for ``μ_T = loc`` and ``σ = scale`` (steps 1-5)."""
        with torch.no_grad():
            if self._by_hand():
                # The first call runs eagerly: it fills the cached factor tensors, which the
                # compiled graph then reads as they are (tracing it with an empty cache would
                # compile twice).
                compiled = self._compiled is not None and bool(self._cotangent_constants)
                kernel = self._compiled if compiled else self._hand_kernel
                return kernel(
                    self._kernel_inputs(tensordict, loc), loc, scale,
                    self._delta(tensordict, loc), *self._multiplier_and_limit(),
                )
            var = scale**2
            grads, q_c0 = self._bound_gradients(tensordict, loc)
            terms = self._cost_terms(self._delta(tensordict, loc), *self._multiplier_and_limit(),
                                     q_c0)
            direction, eta, violated, mgda, norm = self._direction_and_step(
                grads, terms, loc, var
            )
            return _shifted_and_diagnostics(loc, var, direction, eta, violated, mgda, norm)

    def _by_hand(self) -> bool:
        """Whether the bounds' gradients come from the hand-written VJP (the critics allow it
        and the kernels are on, :func:`coxq_torchrl.kernels.enabled`) or from autograd."""
        return self._vjps is not None and kernels_enabled()

    def _multiplier_and_limit(self) -> tuple[Tensor, Tensor]:
        """``(λ, d)``: the loss's current multiplier and cost limit."""
        return self.loss.multiplier, self.loss.q_cost_limit

    def _kernel_inputs(self, tensordict: TensorDictBase, loc: Tensor) -> tuple:
        """``(reward inputs, cost inputs, reward params, cost params)``, the ``critic_inputs``
        of :meth:`_hand_gradients`, looked up in ``tensordict`` and the critics' owner: the
        critics' non-action inputs and their
        :meth:`~coxq_torchrl.kernels.EnsembleVJP.prepared` live parameters."""
        reward, cost = self.loss.critic_ensembles()
        vjp_r, vjp_c = self._vjps
        others_r = vjp_r.other_inputs(tensordict)
        # None: the cost critics read the reward critics' inputs (one concatenated input).
        shared = vjp_c.in_keys == vjp_r.in_keys
        others_c = None if shared else vjp_c.other_inputs(tensordict)
        act_dim = loc.shape[-1]
        prep_r = vjp_r.prepared(reward.params, vjp_r.action_columns(others_r, act_dim))
        prep_c = vjp_c.prepared(
            cost.params, vjp_c.action_columns(others_r if shared else others_c, act_dim)
        )
        for prep, signal in ((prep_r, "reward"), (prep_c, "cost")):
            self._check_num_quantiles(prep[0][-1][2].shape[-1], signal)  # the last bias
        return others_r, others_c, prep_r, prep_c

    def _hand_kernel(
        self,
        critic_inputs: tuple,
        loc: Tensor,
        scale: Tensor,
        delta: Tensor,
        lam: Tensor,
        q_cost_limit: Tensor,
    ) -> tuple[Tensor, dict[str, Tensor]]:
        """Steps 1-5 on tensors alone: ``(μ_E, diagnostics)``, as :meth:`_shift` returns them.

        No TensorDict, no parameter lookup and, when compiled, no host sync: what
        ``compile=True`` hands to ``torch.compile``. ``critic_inputs`` is
        :meth:`_kernel_inputs`'s tuple; then ``μ_T``, ``σ``, ``δ``, ``λ`` and ``d``.
        """
        var = scale**2
        grads, _, terms = self._hand_gradients(critic_inputs, loc, (delta, lam, q_cost_limit))
        direction, eta, violated, mgda, norm = self._direction_and_step(
            grads, terms, loc, var, sync=self._compiled is None
        )
        return _shifted_and_diagnostics(loc, var, direction, eta, violated, mgda, norm)

    def _delta(self, tensordict: TensorDictBase, like: Tensor) -> Tensor:
        """δ per sample, shaped ``like.shape[:-1]`` in ``like``'s dtype."""
        delta = tensordict.get(self.delta_key, None)
        if delta is None:
            return like.new_full(like.shape[:-1], self.delta)
        delta = delta.reshape(like.shape[:-1])
        return delta if delta.dtype == like.dtype else delta.to(like.dtype)

    def _bound_gradients(
        self, tensordict: TensorDictBase, loc: Tensor
    ) -> tuple[Sequence[Tensor], Tensor]:
        """``(grads, q_c)``: ``[∇_u Q_r^UB, −∇_u Q_c^LB(, ∇_u Q_c^mean)]`` (the last only in
        mode ``"cox"``) at ``u = μ_T``, each shaped like ``loc``, and the cost quantiles."""
        if self._by_hand():
            with torch.no_grad():
                return self._gradients_by_hand(tensordict, loc)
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

    def _gradients_by_hand(
        self, tensordict: TensorDictBase, loc: Tensor
    ) -> tuple[Sequence[Tensor], Tensor]:
        """``(grads, q_c)`` of :meth:`_bound_gradients` without autograd (:meth:`_hand_gradients`),
        in the caller's no_grad."""
        grads, q_c, _ = self._hand_gradients(self._kernel_inputs(tensordict, loc), loc)
        return grads, q_c

    def _hand_gradients(
        self,
        critic_inputs: tuple,
        loc: Tensor,
        cost_inputs: tuple[Tensor, Tensor, Tensor] | None = None,
    ) -> tuple[Sequence[Tensor], Tensor, tuple | None]:
        """``(grads, q_c, cost terms)``: the bounds' gradients w.r.t. the quantiles in closed
        form, pulled back through the critics by :class:`EnsembleVJP` (one batched backward for
        the cost ensemble's two cotangents) and ``d tanh``; and :meth:`_cost_terms` of
        ``cost_inputs = (δ, λ, d)`` (``None`` without them).

        Both forwards come first, then every small operation that needs only the quantiles
        (the cotangents, λ_in, the slack), then both backwards: at batch 1 a small operation
        right after the critics' matrix products pays for the cache that their weights
        (1.3 MB per ensemble) flushed, so the small ones are done together.
        """
        vjp_r, vjp_c = self._vjps
        others_r, others_c, prep_r, prep_c = critic_inputs
        action, slope = self._squash.with_grad(loc)
        x = EnsembleVJP.concat(others_r, action, vjp_r.action_index)
        q_r, cache_r = EnsembleVJP.run_forward(x, prep_r)
        if others_c is None:  # the reward critics' input rows
            q_c, cache_c = EnsembleVJP.run_forward(x, prep_c, cache_r[4])
        else:
            x = EnsembleVJP.concat(others_c, action, vjp_c.action_index)
            q_c, cache_c = EnsembleVJP.run_forward(x, prep_c)
        # ∇Q_r^UB and −∇Q_c^LB w.r.t. the quantiles, in one pass.
        ct_r, ct_c = bound_cotangents(
            q_r, q_c, self.beta_r, self.beta_c, correction=self._correction,
            spread=self.reward_ub_spread, reward_fraction=self.reward_ub_fraction,
            cost_fraction=self.cost_lb_fraction, cost_tail=self.cost_lb_tail,
            constants=self._cotangent_constants,
        )
        cotangents = 1
        if self.mode == "cox":
            ct_c = torch.stack([ct_c, cost_mean_grad(q_c)], dim=1)
            cotangents = 2
        terms = None if cost_inputs is None else self._cost_terms(*cost_inputs, q_c)
        # (N, C·B, M) rows for the backward: (N, B, M) and (N, 2, M) already are.
        n, m = q_c.shape[0], q_c.shape[-1]
        g_r = EnsembleVJP._backward(cache_r, ct_r if ct_r.dim() == 3 else ct_r.reshape(n, -1, m), 1)
        if ct_c.dim() != 3:
            ct_c = ct_c.reshape(n, -1, m)
        g_c = EnsembleVJP._backward(cache_c, ct_c, cotangents)
        # d tanh on all three gradients at once.
        return (torch.cat([g_r, g_c]) * slope).unbind(0), q_c, terms

    def _check_num_quantiles(self, num_quantiles: int, signal: str) -> None:
        if num_quantiles != self.loss.num_quantiles:
            raise ValueError(
                f"the {signal} critic outputs {num_quantiles} quantiles but the loss expects "
                f"num_quantiles={self.loss.num_quantiles}."
            )

    def _cost_terms(
        self, delta: Tensor, lam: Tensor, q_cost_limit: Tensor, q_c0: Tensor
    ) -> tuple[Tensor, Tensor, Tensor | None, Tensor]:
        """What the cost quantiles, δ, λ and ``d`` alone decide: ``(δ, weight, slack, flag)``.

        ``"cox"``: ``λ_in`` (step 2), Lemma 2's slack and whether the cap is violated.
        ``"optimistic"``: the penalty weight ``w``, no slack, and whether ``Q_c ≥ d``.
        """
        if self.mode == "optimistic":
            # ORAC: the actor's own penalty weight max(0, λ + c(Q_c − d)), with Q_c over the
            # slots of Q_c^LB.
            value = cost_tail_mean(q_c0, self.cost_lb_fraction, self.cost_lb_tail)
            excess = value - q_cost_limit
            return delta, (lam + self.penalty_coef * excess).clamp_min(0.0), None, excess >= 0
        cvar = cost_cvar(q_c0, self.loss.cvar_fraction)
        excess = cvar - q_cost_limit
        if self.rectify == "cap":
            weight = lam + self.penalty_coef * excess.clamp_min(0.0)
        else:
            weight = (lam + self.penalty_coef * excess).clamp_min(0.0)
        # The cap and Lemma 2's slack: Q_c^CVaR (or Q_c^mean) against d (or cap_limit).
        cap_value = cvar if self.cap_bound == "cvar" else cost_mean(q_c0)
        cap_limit = q_cost_limit if self.cap_limit is None else self.cap_limit
        slack = cap_limit - cap_value
        return delta, weight, slack, slack <= 0

    def _direction_and_step(
        self, grads: Sequence[Tensor], terms: tuple, loc: Tensor, var: Tensor, sync: bool = True
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None, Tensor]:
        """``(v, η, cap violated, MGDA changed v, ‖v‖_Σ)`` per sample (steps 3-4 above) from
        the gradients and :meth:`_cost_terms`; the fourth is ``None`` where Policy-MGDA did not
        run (it changed nothing). ``sync=False``: never read a tensor on the host (compiled)."""
        delta, weight, slack, violated = terms
        g_r, g_c = grads[0], grads[1]
        # v = g_r + λ_in g_c (or + w g_c), as policy_mgda forms it before projecting.
        direction = g_r + weight.unsqueeze(-1) * g_c
        if self.mode == "optimistic":  # the full KL step
            norm = (direction * var * direction).sum(-1).sqrt()  # sigma_norm, no grad
            eta = torch.where(norm > 0, delta / norm.clamp_min(1e-30), torch.zeros_like(norm))
            return direction, eta, violated, None, norm
        changed = None
        if self.mgda == "always":
            direction, changed = project_to_cone(direction, g_r, g_c, var)
        # On the CPU, eager collection skips the projection when no state is over the cap:
        # worth the host sync there. Elsewhere (and in a CUDA graph or compiled) no sync.
        elif not sync or loc.device.type != "cpu" or bool(violated.any()):
            projected, changed = project_to_cone(direction, g_r, g_c, var)
            direction = torch.where(violated.unsqueeze(-1), projected, direction)
            changed = violated & changed
        eta, norm = lemma2_step_and_norm(
            direction, grads[2], var, slack, delta, self.rising_step == "zero"
        )
        return direction, eta, violated, changed, norm


def _shifted_and_diagnostics(
    loc: Tensor, var: Tensor, direction: Tensor, eta: Tensor, violated: Tensor,
    mgda: Tensor | None, norm: Tensor,
) -> tuple[Tensor, dict[str, Tensor]]:
    """``μ_E = μ_T + η Σ v`` (:func:`~coxq_torchrl.functional.shift_loc`'s operations in
    its order) and the diagnostics, each shaped ``(*B, 1)``."""
    eta_1 = eta.unsqueeze(-1)
    diagnostics = {
        "eta": eta_1,
        "cap_violated": violated.unsqueeze(-1),
        "mgda_active": (
            torch.zeros_like(eta_1, dtype=torch.bool) if mgda is None else mgda.unsqueeze(-1)
        ),
        "shift_norm": (eta * norm).unsqueeze(-1),  # ‖η Σ v‖_{Σ⁻¹} = η ‖v‖_Σ
    }
    return loc + eta_1 * var * direction, diagnostics


def ensemble_vjps(critics: ExplorationCritics) -> tuple[EnsembleVJP, EnsembleVJP] | None:
    """Hand-written VJPs of the two critic ensembles, or ``None`` (then autograd).

    They exist where the critics' owner exposes its ensembles
    (:class:`~coxq_torchrl.modules.ExplorationCriticEnsembles`) and both are ReLU MLPs with
    biases that read the action once (:meth:`~coxq_torchrl.kernels.EnsembleVJP.from_plan`).
    """
    if not isinstance(critics, ExplorationCriticEnsembles):
        return None
    ensembles = critics.critic_ensembles()
    if ensembles is None:
        return None
    vjps = tuple(
        EnsembleVJP.from_plan(stacked_mlp_plan(e.network, e.params), e.action_key)
        for e in ensembles
    )
    return None if None in vjps else vjps
