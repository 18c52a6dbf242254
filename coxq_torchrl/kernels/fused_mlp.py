"""One autograd node for an ensemble of ReLU MLPs over stacked parameters.

:class:`~coxq_torchrl.kernels.stacked_mlp.StackedMLPPlan` evaluates ``N`` critics as a
chain of batched matrix products. Through autograd that chain is about a dozen nodes per pass
(bias views, transposes, the expand of the shared input, products, ReLUs), and each weight gradient
comes out transposed (autograd differentiates ``Wᵀ``), so accumulating it into ``.grad``
costs one more copy per layer. Here the whole ensemble is one :class:`torch.autograd.Function`
with a hand-written backward:

* forward: ``h_l = relu(b_l + h_{l-1} W_lᵀ)`` per layer (``baddbmm``, the ReLU in place);
  only the layers' outputs are kept: they are both what the weight gradient multiplies and
  the ReLU's mask;
* backward: the gradient through each ReLU is ``threshold_backward`` on the saved output,
  in place on the product that made it (no new buffer per layer), each weight gradient one
  batched product already in ``W``'s layout, each bias gradient a sum over the batch.

The values and the input gradient are the plain chain's bit for bit (the same products with
the same operands); each weight gradient is ``gᵀh`` where autograd forms ``(hᵀg)ᵀ``, which
some BLAS builds (AVX2) round differently in the last bits. It is for float32/float64 without
autocast: under bf16 autocast the same Function (weights cast once per call) measured no
faster than the plain chain that autocast casts, so :class:`StackedMLPPlan` keeps the plain
chain there.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["stacked_relu_mlp"]


class _StackedReLUMLP(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x_BI: Tensor, *params: Tensor) -> Tensor:
        weights, biases = params[0::2], params[1::2]
        depth = len(weights)
        h = x_BI.unsqueeze(0).expand(weights[0].shape[0], -1, -1)
        hidden = []
        for layer in range(depth):
            h = torch.baddbmm(biases[layer].unsqueeze(-2), h, weights[layer].transpose(-1, -2))
            if layer < depth - 1:
                h = h.relu_()  # in place: the product does not need its output for backward
                hidden.append(h)
        ctx.save_for_backward(x_BI, *weights, *hidden)
        return h

    @staticmethod
    def backward(ctx, grad_NBO: Tensor):
        x_BI, *rest = ctx.saved_tensors
        depth = len(rest) // 2 + 1
        weights, hidden = rest[:depth], rest[depth:]
        needs = ctx.needs_input_grad
        g = grad_NBO
        grads: list[Tensor | None] = [None] * (2 * depth)
        grad_x = None
        for layer in reversed(range(depth)):
            if layer > 0:
                h_in = hidden[layer - 1]
            else:
                h_in = x_BI.unsqueeze(0).expand(weights[0].shape[0], -1, -1)
            if needs[1 + 2 * layer]:
                # Directly in W's (N, out, in) layout: .grad takes it without a copy.
                grads[2 * layer] = torch.bmm(g.transpose(-1, -2), h_in)
            if needs[2 + 2 * layer]:
                grads[2 * layer + 1] = g.sum(1)
            if layer > 0:
                # Through the ReLU: zeroed in place where its saved output is.
                g = torch.bmm(g, weights[layer])
                torch.ops.aten.threshold_backward.grad_input(g, h_in, 0, grad_input=g)
            elif needs[0]:
                grad_x = torch.bmm(g, weights[0]).sum(0)
        return grad_x, *grads


def stacked_relu_mlp(x_BI: Tensor, weights: list[Tensor], biases: list[Tensor]) -> Tensor:
    """``N`` ReLU MLPs on one shared input, as one autograd node; shape ``(N, B, out)``.

    Args:
        x_BI: the input every network reads, ``(B, in)``.
        weights: per layer, the stacked ``nn.Linear`` weights ``(N, out, in)``.
        biases: per layer, the stacked biases ``(N, out)``.

    ReLU follows every layer but the last. Float32 or float64, no autocast: under autocast the
    plain chain of ``baddbmm`` (which autocast casts) is as fast (see the module docstring).

    Examples:
        >>> ws = [torch.randn(3, 8, 4), torch.randn(3, 2, 8)]
        >>> bs = [torch.randn(3, 8), torch.randn(3, 2)]
        >>> x = torch.randn(5, 4)
        >>> out = stacked_relu_mlp(x, ws, bs)
        >>> plain = torch.baddbmm(bs[1].unsqueeze(1),
        ...     torch.baddbmm(bs[0].unsqueeze(1), x.expand(3, -1, -1), ws[0].mT).relu(), ws[1].mT)
        >>> out.shape, torch.equal(out, plain)
        (torch.Size([3, 5, 2]), True)
    """
    if len(weights) != len(biases) or not weights:
        raise ValueError(
            f"weights and biases must be equally long and non-empty, got {len(weights)} "
            f"weights and {len(biases)} biases."
        )
    if torch.is_autocast_enabled(x_BI.device.type):
        raise ValueError(
            f"stacked_relu_mlp runs in the inputs' dtype ({x_BI.dtype}); autocast is enabled "
            f"for {x_BI.device.type!r}: call the plain chain there."
        )
    params = [p for pair in zip(weights, biases, strict=True) for p in pair]
    return _StackedReLUMLP.apply(x_BI, *params)
