r"""Input gradients of a stacked ReLU-MLP critic ensemble, written out by hand.

COX exploration needs, at every collection step, the gradient of a few scalar functions of the
critics' quantiles (the bounds of docs/ALGORITHM.md, "Bounds from the critics") with respect
to the action. At the batch sizes of collection (one state per env) autograd's graph building
and engine dominate the cost of that gradient. For the architecture the library builds (an
``nn.Sequential`` of ``nn.Linear`` layers and ``ReLU``\ s, run as a chain of ``baddbmm`` over
the stacked parameters, :func:`~coxq_torchrl.kernels.stacked_mlp.stacked_mlp_plan`), the
vector-Jacobian product is short enough to write down:

* forward: ``z_k = h_{k-1} W_kᵀ + b_k``, ``h_k = relu(z_k)``, the output is ``z_L``;
* backward for a cotangent ``G`` of the output: ``G_{k-1} = (G_k W_k) ⊙ [h_{k-1} > 0]`` and the
  input gradient is ``G_0 W_1`` restricted to the action columns, summed over the critics.

Several cotangents of one forward pass (e.g. ``−∇Q_c^LB`` and ``∇Q_c^mean`` of the same cost
ensemble) go through one batched backward. The forward is the plan's own sequence of
operations, so its quantiles are bitwise those of ``critic_quantiles``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import Tensor, nn

from coxq_torchrl.kernels.stacked_mlp import StackedMLPPlan

__all__ = ["EnsembleVJP"]


class EnsembleVJP:
    """Forward pass and action-gradient VJP of a stacked ReLU-MLP ensemble.

    Built from a :class:`~coxq_torchrl.kernels.stacked_mlp.StackedMLPPlan` whose steps are
    biased ``Linear`` layers separated by ``nn.ReLU`` (what
    :func:`~coxq_torchrl.modules.make_quantile_critic` builds); :meth:`from_plan` returns
    ``None`` for anything else, and callers then use autograd. The parameters are read at each
    call from the stacked parameter TensorDict passed in (the loss's live ones).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torch import nn
        >>> from torchrl.modules import MLP, ValueOperator
        >>> from coxq_torchrl.kernels.stacked_mlp import stacked_mlp_plan
        >>> def critic():  # what make_quantile_critic builds: obs ‖ action → ReLU MLP
        ...     mlp = MLP(in_features=5, out_features=4, num_cells=[8], activation_class=nn.ReLU)
        ...     return ValueOperator(mlp, in_keys=["observation", "action"])
        >>> critics = [critic() for _ in range(2)]
        >>> params = torch.stack([TensorDict.from_module(c) for c in critics]).detach()
        >>> vjp = EnsembleVJP.from_plan(stacked_mlp_plan(critics[0], params), "action")
        >>> td = TensorDict(observation=torch.randn(5, 3), batch_size=[5])
        >>> action = torch.rand(5, 2)
        >>> q, cache = vjp.forward(td, action, params)
        >>> grad = vjp.backward(cache, torch.ones(2, 1, 5, 4))  # d(sum of q)/d(action)
        >>> q.shape, grad.shape
        (torch.Size([2, 5, 4]), torch.Size([1, 5, 2]))
    """

    def __init__(
        self,
        in_keys: Sequence[NestedKey],
        action_key: NestedKey,
        layers: Sequence[tuple[NestedKey, NestedKey]],
    ) -> None:
        self.in_keys = tuple(in_keys)
        self.action_key = action_key
        self.action_index = self.in_keys.index(action_key)
        # (weight key, bias key) per Linear; a ReLU between each consecutive pair.
        self.layers = tuple(layers)
        # The parameters of the last TensorDict read and the views the forward uses, looked
        # up once. Optimiser steps and load_state_dict write in place, so the views stay
        # live; .to() swaps a parameter's storage, which the data pointers detect.
        self._cached: tuple | None = None

    def _parameters(self, params: TensorDictBase) -> tuple:
        """``(layers, weights)`` from ``params``: ``(weight, weight.mT, bias.unsqueeze(-2))`` per
        layer and the weights after the first (what the backward multiplies by)."""
        cached = self._cached
        if (
            cached is None
            or cached[0] is not params
            or any(p.data_ptr() != ptr for p, ptr in zip(cached[1], cached[2], strict=True))
        ):
            # Detached: views of parameters that need no grad, so that in-place optimiser
            # steps on the parameters leave them valid views (in eager and compiled calls).
            flat = [params.get(k) for pair in self.layers for k in pair]
            tensors = [(w.detach(), b.detach()) for w, b in zip(flat[::2], flat[1::2], strict=True)]
            views = [(w, w.mT, b.unsqueeze(-2)) for w, b in tensors]
            # The last item: the first layer's action columns by column slice, filled lazily.
            cached = (params, flat, [t.data_ptr() for t in flat], views,
                      [w for w, _ in tensors[1:]], {})
            self._cached = cached
        return cached

    @staticmethod
    def _action_columns(cached: tuple, cols: slice) -> Tensor:
        """``W_1[..., cols]`` of the parameters of ``cached`` (a view, looked up once)."""
        key = (cols.start, cols.stop)
        view = cached[5].get(key)
        if view is None:
            view = cached[5][key] = cached[3][0][0][..., cols]
        return view

    def __getstate__(self) -> dict:
        # Collector workers rebuild the cache from their own copy of the parameters.
        return {**self.__dict__, "_cached": None}

    @classmethod
    def from_plan(cls, plan: StackedMLPPlan | None, action_key: NestedKey) -> EnsembleVJP | None:
        """An :class:`EnsembleVJP` for ``plan``, or ``None`` where it does not apply.

        It applies to ``Linear (ReLU Linear)*`` with biases, with ``action_key`` among the
        plan's inputs exactly once.
        """
        if plan is None or list(plan.in_keys).count(action_key) != 1:
            return None
        layers: list[tuple[NestedKey, NestedKey]] = []
        expect_linear = True
        for step in plan.steps:
            if expect_linear:
                if step[0] != "linear" or step[2] is None:
                    return None
                layers.append((step[1], step[2]))
            elif step[0] != "act" or type(step[1]) is not nn.ReLU:
                return None
            expect_linear = not expect_linear
        if expect_linear:  # ended on an activation (or empty)
            return None
        return cls(plan.in_keys, action_key, layers)

    def inputs(self, tensordict: TensorDictBase, action: Tensor) -> tuple[Tensor, slice]:
        """The critics' concatenated input at ``action``, ``(*B, F)``, and its action columns.

        Ensembles with the same input keys can share it (:meth:`forward` takes it as ``x``).
        """
        others = self.other_inputs(tensordict)
        return (
            self.concat(others, action, self.action_index),
            self.action_columns(others, action.shape[-1]),
        )

    def other_inputs(self, tensordict: TensorDictBase) -> list[Tensor]:
        """The critics' inputs other than the action, in the order of :attr:`in_keys`."""
        return [tensordict.get(k) for k in self.in_keys if k != self.action_key]

    def action_columns(self, others: Sequence[Tensor], action_dim: int) -> slice:
        """Where the action sits in :meth:`concat`'s columns."""
        start = sum(t.shape[-1] for t in others[: self.action_index])
        return slice(start, start + action_dim)

    @staticmethod
    def concat(others: Sequence[Tensor], action: Tensor, index: int) -> Tensor:
        """The concatenated input, ``action`` at position ``index`` among ``others``."""
        return torch.cat([*others[:index], action, *others[index:]], dim=-1)

    def forward(
        self,
        tensordict: TensorDictBase | None,
        action: Tensor | None,
        params: TensorDictBase,
        *,
        x: tuple[Tensor, slice] | None = None,
    ) -> tuple[Tensor, tuple]:
        """Quantiles ``(N, *B, M)`` at ``action`` and what :meth:`backward` needs.

        ``tensordict`` holds the non-action inputs; ``action`` has shape ``(*B, A)``; or ``x``
        is their :meth:`inputs` (then both may be ``None``). It runs under
        ``torch.no_grad()``: no graph is built, to the parameters or to ``action``.
        """
        with torch.no_grad():  # no graph to the parameters
            return self._forward(self.inputs(tensordict, action) if x is None else x, params)

    def _forward(
        self, x: tuple[Tensor, slice], params: TensorDictBase, rows: Tensor | None = None
    ) -> tuple[Tensor, tuple]:
        """:meth:`forward` on :meth:`inputs`, in the caller's grad mode (no_grad). ``rows``:
        the input as ``(N, B, F)`` rows, the last item of another ensemble's cache on the same
        ``x`` (made here if ``None`` or not ``N`` deep)."""
        return self.run_forward(x[0], self.prepared(params, x[1]), rows)

    def prepared(self, params: TensorDictBase, act_cols: slice) -> tuple:
        """What :meth:`run_forward` reads of ``params``: ``(layers, weights, w_act)``, the
        per-layer ``(weight, weight.mT, bias.unsqueeze(-2))``, the weights after the first
        (what the backward multiplies by) and the first layer's action columns; views of
        the live parameters, looked up once."""
        cached = self._parameters(params)
        return cached[3], cached[4], self._action_columns(cached, act_cols)

    @staticmethod
    def run_forward(
        inputs: Tensor, prepared: tuple, rows: Tensor | None = None
    ) -> tuple[Tensor, tuple]:
        """The forward on the concatenated ``(*B, F)`` input with :meth:`prepared` parameters:
        quantiles ``(N, *B, M)`` and the cache of :meth:`backward`. Tensors in, tensors out, no
        lookups: ``torch.compile`` traces it."""
        layers, weights, w_act = prepared
        batch = inputs.shape[:-1]
        weight, weight_t, bias = layers[0]
        if rows is None or rows.shape[0] != weight.shape[0]:
            rows = inputs.reshape(1, -1, inputs.shape[-1]).expand(weight.shape[0], -1, -1)
        h = torch.baddbmm(bias, rows, weight_t)
        hidden = []
        for _, weight_t, bias in layers[1:]:
            # In place: the backward reads ReLU's output, never its input.
            h = torch.relu_(h)
            hidden.append(h)
            h = torch.baddbmm(bias, h, weight_t)
        q = h if len(batch) == 1 else h.reshape(h.shape[0], *batch, h.shape[-1])
        return q, (weights, hidden, batch, w_act, rows)

    @staticmethod
    def backward(cache: tuple, cotangent: Tensor) -> Tensor:
        """``Σ_n G_n · ∂q_n/∂action`` for ``C`` cotangents at once, shape ``(C, *B, A)``.

        ``cotangent`` has shape ``(N, C, *B, M)``: ``C`` cotangents of the ``(N, *B, M)``
        quantiles of :meth:`forward` (e.g. the gradients of several bounds w.r.t. them).
        """
        n, c = cotangent.shape[:2]
        with torch.no_grad():
            return EnsembleVJP._backward(
                cache, cotangent.reshape(n, -1, cotangent.shape[-1]), c
            )

    @staticmethod
    def _backward(cache: tuple, g: Tensor, c: int) -> Tensor:
        """:meth:`backward` for the cotangents as ``(N, C·B, M)`` rows (cotangent-major), in the
        caller's grad mode (no_grad)."""
        weights, hidden, batch, w_act = cache[:4]
        n, rows = g.shape[0], g.shape[1] // c
        # Every product is one bmm over the stacked weights.
        for k in range(len(weights) - 1, -1, -1):
            g = torch.bmm(g, weights[k])  # N, C·B, H_k
            # ReLU's backward at its output, as autograd runs it: g where h > 0, else 0.
            if c == 1 or rows == 1:  # (N, C, H) against (N, 1, H) broadcasts
                g = torch.ops.aten.threshold_backward(g, hidden[k], 0)
            else:
                g = torch.ops.aten.threshold_backward(
                    g.view(n, c, rows, -1), hidden[k].unsqueeze(1), 0
                ).view(n, c * rows, -1)
        g = torch.bmm(g, w_act).sum(0)  # C·B, A
        return g if len(batch) == 0 else g.reshape(c, *batch, g.shape[-1])
