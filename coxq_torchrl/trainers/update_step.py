"""The gradient step of the off-policy update: eager, ``torch.compile``d, bf16, CUDA graph.

``optim.compile=true`` compiles the loss, the sum of its terms and their backward as one graph
(``dynamic=False``), with the inductor options of
:mod:`~coxq_torchrl.trainers.compile_options` (ReLU masks are recomputed in the backward, not
stored as bool tensors, which inductor's CPU code writes and reads slowly).

``optim.precision=bf16`` runs the loss under ``torch.autocast(dtype=torch.bfloat16)``: the
matrix products (the critics' and actor's layers) take bf16 inputs, while the weights, their
gradients, the optimiser state and everything after the networks' outputs (targets, quantile
losses, log-probs, reductions) stay float32 (the networks cast their outputs back). It pays off
only where the hardware multiplies bf16 natively: CUDA, or a CPU with AMX or AVX-512-BF16;
elsewhere it is refused.

``optim.cudagraphs=true`` (``device=cuda`` only) wraps the step in
``tensordict.nn.CudaGraphModule``: after a few eager warm-up calls the forward and backward
are captured once and replayed, with no Python or kernel-launch cost per update. Gradients then
live in the graph's buffers, so they are zeroed in place, never set to ``None``.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from contextlib import nullcontext

import torch
from tensordict import TensorDict, TensorDictBase

from coxq_torchrl.trainers.compile_options import inductor_options
from coxq_torchrl.utils.devices import check_update_options

__all__ = ["CRITIC_GROUPS", "make_grad_step", "matmul_autocast", "step_optimizers"]

log = logging.getLogger(__name__)

# Optimisers that step on every update (the others wait for the policy_delay-th).
CRITIC_GROUPS = ("critic", "cost_critic")


def step_optimizers(
    optimizers: dict[str, torch.optim.Optimizer],
    update: int,
    *,
    policy_delay: int,
    lambda_frozen_updates: int,
    set_to_none: bool = True,
) -> list[str]:
    """Step the optimisers that update number ``update`` (0-based) steps, then zero every
    gradient; returns the names of those stepped.

    The critics (:data:`CRITIC_GROUPS`: reward, and cost with ``optim.lr_cost_critic``) step
    on every update; the actor, α and λ on every ``policy_delay``-th, λ not at all during the
    first ``lambda_frozen_updates``. The gradients of the others are dropped.
    ``set_to_none=False`` zeroes them in place (a CUDA graph keeps its gradient buffers).

    Examples:
        >>> import torch
        >>> p = torch.nn.Parameter(torch.zeros(1))
        >>> opts = {k: torch.optim.SGD([p], lr=1.0) for k in ("critic", "actor", "lambda")}
        >>> [step_optimizers(opts, n, policy_delay=2, lambda_frozen_updates=2) for n in range(4)]
        [['critic'], ['critic', 'actor'], ['critic'], ['critic', 'actor', 'lambda']]
    """
    policy_step = (update + 1) % policy_delay == 0
    stepped = []
    for name, opt in optimizers.items():
        if name in CRITIC_GROUPS or (
            policy_step and not (name == "lambda" and update < lambda_frozen_updates)
        ):
            opt.step()
            stepped.append(name)
        opt.zero_grad(set_to_none=set_to_none)
    return stepped


def matmul_autocast(precision: str, device: torch.device | str):
    """The context the loss runs in: bf16 autocast for ``"bf16"``, nothing for ``"fp32"``."""
    if precision == "fp32":
        return nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=torch.bfloat16)


def make_grad_step(
    loss: torch.nn.Module,
    *,
    compile: bool = False,
    precision: str = "fp32",
    cudagraphs: bool = False,
    device: torch.device | str = "cpu",
    warmup: int = 3,
) -> Callable[[TensorDictBase], TensorDictBase]:
    """``step(batch) -> loss outputs (detached)``: the loss, the sum of its ``loss_*`` terms and
    their backward. The optimisers and the target update stay with the caller.

    Args:
        loss: a TorchRL loss module whose output holds ``loss_*`` entries.
        compile: ``torch.compile`` the loss and the sum of its terms (``dynamic=False``, the
            options of :mod:`~coxq_torchrl.trainers.compile_options`); ``backward`` runs the
            compiled backward. The first call runs eagerly, the next ones compiled.
        precision: ``"fp32"`` or ``"bf16"`` (see the module docstring).
        cudagraphs: wrap the step in ``tensordict.nn.CudaGraphModule`` (CUDA only). The
            caller must then zero gradients in place (``zero_grad(set_to_none=False)``).
        device: where the loss lives.
        warmup: eager calls before the CUDA graph is captured.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> class Toy(torch.nn.Module):
        ...     def __init__(self):
        ...         super().__init__()
        ...         self.w = torch.nn.Parameter(torch.ones(2))
        ...     def forward(self, td):
        ...         return TensorDict(loss_w=(self.w * td["x"]).sum())
        >>> toy = Toy()
        >>> step = make_grad_step(toy)
        >>> out = step(TensorDict(x=torch.tensor([1.0, 2.0])))
        >>> toy.w.grad
        tensor([1., 2.])
    """
    check_update_options(precision, cudagraphs, device)

    def grad_step(batch: TensorDictBase) -> TensorDictBase:
        with matmul_autocast(precision, device):
            out = loss(batch)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        total.backward()
        return out.detach()

    step = grad_step
    if compile:
        step = _compiled_grad_step(loss, precision, device)
    if cudagraphs:
        from tensordict.nn import CudaGraphModule

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", category=UserWarning)
            step = CudaGraphModule(step, warmup=warmup, in_keys=[], out_keys=[])
    return step


def _compiled_grad_step(
    loss: torch.nn.Module, precision: str, device: torch.device | str
) -> Callable[[TensorDictBase], TensorDictBase]:
    """The compiled step: one graph for the loss and the sum of its terms (its backward is
    compiled with it by AOTAutograd), called from a plain function that runs ``backward``.

    Compiling around ``backward`` would break the graph there and make Dynamo rebuild the
    output TensorDict and compile its ``detach``, one small frame per entry; a graph that
    takes the batch and returns tensors costs one guard check and one call.
    """

    def loss_and_total(batch: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        with matmul_autocast(precision, device):
            out = loss(batch)
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        return total, {k: v.detach() for k, v in out.items()}

    compiled = torch.compile(loss_and_total, dynamic=False, options=inductor_options())
    forward = [loss_and_total]

    def grad_step(batch: TensorDictBase) -> TensorDictBase:
        total, values = forward[0](batch)
        # The first call runs eagerly: TorchRL's losses create state on first use (SAC's
        # target-entropy buffer, a contiguous copy of the action spec's bounds), which would
        # fail the first graph's guards and compile the step a second time.
        forward[0] = compiled
        total.backward()
        return TensorDict(values, batch_size=[])

    return grad_step
