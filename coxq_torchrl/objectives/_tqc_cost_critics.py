"""The reward and cost critic ensembles of :class:`~coxq_torchrl.objectives.TQCCostLoss`.

How the loss evaluates them (``vmap`` over the copies, or one stacked pass for standard MLP
critics, :mod:`coxq_torchrl.kernels.stacked_mlp`), checks what they output, and carries them
through pickling to collector worker processes.
"""

from __future__ import annotations

from typing import Literal

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import Tensor

from coxq_torchrl._compat import vmap_func
from coxq_torchrl.kernels.stacked_mlp import stacked_mlp_plan
from coxq_torchrl.modules.critic_source import CriticEnsemble

__all__ = ["CriticEnsembles", "Signal"]

Signal = Literal["reward", "cost"]


class CriticEnsembles:
    """Mixin of a TQC loss with a second, cost, ensemble next to TorchRL's reward ensemble."""

    def _add_cost_ensemble(
        self,
        cost_qvalue_network: TensorDictModule,
        num_cost_qvalue_nets: int,
        compare_against: list[torch.nn.Parameter] | None,
    ) -> None:
        """Copy the cost critic (and its target) ``num_cost_qvalue_nets`` times, as TorchRL
        copies the reward critic, and plan both ensembles' forward passes."""
        self.convert_to_functional(
            cost_qvalue_network,
            "cost_qvalue_network",
            num_cost_qvalue_nets,
            create_target_params=True,
            compare_against=compare_against,
        )
        self._make_cost_vmap()
        self.num_cost_qvalue_nets = num_cost_qvalue_nets
        # Standard MLP critics skip vmap's per-call overhead (same function; see stacked_mlp).
        self._plans = {
            "reward": None
            if self.deactivate_vmap
            else stacked_mlp_plan(self.qvalue_network, self.qvalue_network_params),
            "cost": None
            if self.deactivate_vmap
            else stacked_mlp_plan(self.cost_qvalue_network, self.cost_qvalue_network_params),
        }

    def _make_cost_vmap(self) -> None:
        self._vmap_cost_qnetworkN0 = vmap_func(
            self.cost_qvalue_network,
            (None, 0),
            randomness=self.vmap_randomness,
            pseudo_vmap=self.deactivate_vmap,
        )

    # vmap'd critics are closures, which pickle cannot carry to collector worker processes;
    # they are rebuilt from the (picklable) modules on arrival.
    _VMAP_ATTRS = ("_vmap_qnetworkN0", "_vmap_cost_qnetworkN0")

    def __getstate__(self) -> dict:
        state = dict(super().__getstate__())
        for name in self._VMAP_ATTRS:
            state.pop(name, None)
        state.pop("_cache", None)
        return state

    def __setstate__(self, state: dict) -> None:
        super().__setstate__(state)
        self._make_vmap()
        self._make_cost_vmap()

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

    def critic_ensembles(self) -> tuple[CriticEnsemble, CriticEnsemble] | None:
        """The reward and cost ensembles (module, live stacked parameters, action key), for
        the exploration module's hand-written gradients
        (:class:`~coxq_torchrl.modules.ExplorationCriticEnsembles`); ``None`` with
        ``deactivate_vmap=True``, where the critics are evaluated one by one."""
        if self.deactivate_vmap:
            return None
        action = self.tensor_keys.action
        return (
            CriticEnsemble(self.qvalue_network, self.qvalue_network_params, action),
            CriticEnsemble(self.cost_qvalue_network, self.cost_qvalue_network_params, action),
        )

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

    def _buffer_quantiles(self, tensordict: TensorDictBase, signal: Signal) -> Tensor:
        """One ensemble at the buffer actions with live parameters, ``(N, *B, M)``."""
        if signal == "reward":
            network, params = self.qvalue_network, self.qvalue_network_params
        else:
            network, params = self.cost_qvalue_network, self.cost_qvalue_network_params
        return self._quantiles(
            tensordict.select(*network.in_keys, strict=False), params, signal
        )

    def _buffer_cost_value(self, tensordict: TensorDictBase) -> Tensor:
        """``Q_c(s, a)`` at the buffer actions (no gradient), for a term called on its own."""
        with torch.no_grad():
            return self._cost_value(self._buffer_quantiles(tensordict, "cost"))
