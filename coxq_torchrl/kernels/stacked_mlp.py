"""A fast path for evaluating an ensemble of MLP critics with batched matrix multiplies.

``TQCLoss`` evaluates its ensemble with ``torch.vmap`` over a functional call of the critic
module. That is general but costs about a millisecond of Python per call, which dominates at
collection time (one state, ten critics, several calls per step). For the common architecture,
a ``ValueOperator`` over an ``nn.Sequential`` of ``nn.Linear`` layers and stateless
activations (``torchrl.modules.MLP``), the same function is a chain of ``baddbmm`` over the
stacked parameters. :func:`stacked_mlp_plan` recognises that architecture and returns a plan;
anything else returns ``None`` and callers keep the vmap path. ReLU MLPs with biases (the
critics of :func:`~coxq_torchrl.modules.make_quantile_critic`) run as one autograd node,
:func:`~coxq_torchrl.kernels.fused_mlp.stacked_relu_mlp` (same values), except under
autocast.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import Tensor, nn

from coxq_torchrl.kernels.fused_mlp import stacked_relu_mlp

__all__ = ["StackedMLPPlan", "stacked_mlp_plan"]

# Elementwise activations without parameters or state: safe to apply to stacked activations.
_STATELESS = (nn.ReLU, nn.Tanh, nn.ELU, nn.SiLU, nn.GELU, nn.LeakyReLU, nn.Sigmoid, nn.Softplus,
              nn.Identity, nn.Mish)


@dataclass(frozen=True)
class StackedMLPPlan:
    """How to run an ensemble of one MLP critic from the loss's stacked parameters."""

    in_keys: tuple[NestedKey, ...]
    out_key: NestedKey
    # ("linear", weight key, bias key or None) or ("act", module)
    steps: tuple[tuple, ...]
    # Linear layers with biases separated by nn.ReLU: stacked_relu_mlp outside autocast.
    fused: bool = False

    def __call__(
        self, tensordict: TensorDictBase, params: TensorDictBase, detach: bool = False
    ) -> Tensor:
        """Critic outputs for every network, shape ``(N, *B, out)``.

        ``detach`` cuts the graph to the parameters (cheaper than detaching the whole
        parameter TensorDict first).
        """
        x = torch.cat([tensordict.get(k) for k in self.in_keys], dim=-1)
        batch = x.shape[:-1]
        if self.fused and not torch.is_autocast_enabled(x.device.type):
            layers = self.steps[0::2]
            weights = [params.get(step[1]) for step in layers]
            biases = [params.get(step[2]) for step in layers]
            if detach:
                weights = [w.detach() for w in weights]
                biases = [b.detach() for b in biases]
            x = stacked_relu_mlp(x.reshape(-1, x.shape[-1]), weights, biases)
            return x.reshape(x.shape[0], *batch, x.shape[-1])
        n = params.batch_size[0] if params.batch_size else None
        x = x.reshape(1, -1, x.shape[-1])
        prev = None  # the kind of the previous step
        for step in self.steps:
            if step[0] == "linear":
                weight = params.get(step[1])
                if detach:
                    weight = weight.detach()
                if n is None:
                    n = weight.shape[0]
                w = weight.transpose(-1, -2)
                if step[2] is None:
                    x = torch.matmul(x, w)
                else:
                    bias = params.get(step[2])
                    if detach:
                        bias = bias.detach()
                    x = torch.baddbmm(bias.unsqueeze(-2), x.expand(n, -1, -1), w)
            elif isinstance(step[1], nn.ReLU) and prev == "linear":
                # In place: the matrix product before it does not need its output for backward.
                x = torch.relu_(x)
            else:
                x = step[1](x)
            prev = step[0]
        if x.dtype in (torch.bfloat16, torch.float16):
            x = x.float()  # bf16 autocast: matrix products only; losses read float32
        return x.reshape(x.shape[0], *batch, x.shape[-1])


def stacked_mlp_plan(network: TensorDictModule, params: TensorDictBase) -> StackedMLPPlan | None:
    """A :class:`StackedMLPPlan` for ``network`` with stacked ``params``, or ``None``.

    Recognised: a TensorDictModule with one out_key whose module is an ``nn.Sequential`` of
    ``nn.Linear`` and stateless activations, that concatenates its inputs (as
    ``torchrl.modules.MLP`` does), with parameters under ``("module", "<index>", "weight"|"bias")``.
    """
    module = getattr(network, "module", None)
    if len(getattr(network, "out_keys", ())) != 1 or not isinstance(module, nn.Sequential):
        return None
    # Only MLP concatenates several inputs itself; a plain Sequential takes exactly one.
    from torchrl.modules import MLP

    if len(network.in_keys) > 1 and not isinstance(module, MLP):
        return None
    keys = set(params.keys(True, True))
    steps: list[tuple] = []
    for idx, layer in enumerate(module):
        if isinstance(layer, nn.Linear):
            w = ("module", str(idx), "weight")
            b = ("module", str(idx), "bias")
            if w not in keys:
                return None
            steps.append(("linear", w, b if layer.bias is not None else None))
        elif isinstance(layer, _STATELESS) and not list(layer.parameters()):
            steps.append(("act", layer))
        else:
            return None
    if not steps or steps[0][0] != "linear":
        return None
    fused = (
        len(steps) % 2 == 1
        and all(step[0] == "linear" and step[2] is not None for step in steps[0::2])
        and all(type(step[1]) is nn.ReLU for step in steps[1::2])
    )
    return StackedMLPPlan(tuple(network.in_keys), network.out_keys[0], tuple(steps), fused)
