"""The ensemble ReLU MLP as one autograd node (coxq_torchrl/kernels/fused_mlp.py): its
hand-written backward against finite differences (gradcheck, float64) and against autograd
through the plain ``baddbmm`` chain (float32: values and input gradients bit-identical, weight
gradients to the last bits), how the critic plan routes to
it, and the refusals."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from coxq_torchrl.kernels import stacked_mlp_plan, stacked_relu_mlp
from coxq_torchrl.modules import make_quantile_critic
from coxq_torchrl.utils.devices import bf16_support

N, B, IN, HID, OUT = 3, 7, 5, 6, 4


def _params(dtype, seed=0, sizes=(IN, HID, HID, OUT)):
    gen = torch.Generator().manual_seed(seed)
    ws = [torch.randn(N, o, i, generator=gen, dtype=dtype) / i**0.5
          for i, o in zip(sizes[:-1], sizes[1:], strict=True)]
    bs = [0.3 * torch.randn(N, o, generator=gen, dtype=dtype) for o in sizes[1:]]
    x = torch.randn(B, sizes[0], generator=gen, dtype=dtype)
    return x, [w.requires_grad_() for w in ws], [b.requires_grad_() for b in bs]


def _plain(x, ws, bs):
    """The chain autograd differentiates: what StackedMLPPlan ran before."""
    h = x.unsqueeze(0).expand(N, -1, -1)
    for layer, (w, b) in enumerate(zip(ws, bs, strict=True)):
        h = torch.baddbmm(b.unsqueeze(-2), h, w.transpose(-1, -2))
        if layer < len(ws) - 1:
            h = torch.relu_(h)
    return h


def test_gradcheck_float64_every_input():
    x, ws, bs = _params(torch.float64)
    x.requires_grad_()
    # gradcheck perturbs by 1e-6: no pre-activation may sit that close to the ReLU's kink.
    with torch.no_grad():
        pre = torch.baddbmm(bs[0].unsqueeze(-2), x.expand(N, -1, -1), ws[0].mT)
    assert pre.abs().min() > 1e-3
    assert torch.autograd.gradcheck(
        lambda x, *p: stacked_relu_mlp(x, list(p[0::2]), list(p[1::2])),
        (x, *[t for pair in zip(ws, bs, strict=True) for t in pair]),
    )


@pytest.mark.parametrize(("x_grad", "params_grad"), [(False, True), (True, False), (True, True)])
def test_float32_values_and_gradients_are_bit_identical_to_autograd(x_grad, params_grad):
    outs, grads = [], []
    for fn in (_plain, stacked_relu_mlp):
        x, ws, bs = _params(torch.float32, seed=1, sizes=(IN, 64, 64, OUT))
        x.requires_grad_(x_grad)
        if not params_grad:  # the actor's pass: critics detached, gradient to the action
            ws, bs = [w.detach() for w in ws], [b.detach() for b in bs]
        out = fn(x, ws, bs)
        out.backward(torch.linspace(-1, 1, out.numel()).reshape(out.shape))
        outs.append(out.detach())
        grads.append([t.grad for t in (x, *ws, *bs)])
    assert torch.equal(outs[0], outs[1])
    x_plain, *p_plain = grads[0]
    x_fused, *p_fused = grads[1]
    assert (x_plain is None) == (x_fused is None)
    if x_plain is not None:  # the same products in the same order as autograd's
        assert torch.equal(x_plain, x_fused)
    for plain, fused in zip(p_plain, p_fused, strict=True):
        assert (plain is None) == (fused is None)
        if plain is not None:
            # The weight gradient is gᵀh here and (hᵀg)ᵀ in autograd: the same sums, but some
            # BLAS kernels (AVX2 builds) accumulate the two layouts in another order, so they
            # may differ in the last bits (bit-identical on AVX-512 builds).
            torch.testing.assert_close(fused, plain, rtol=1e-6, atol=1e-7)
            assert fused.is_contiguous()


def test_relu_gradient_is_zero_for_dead_units():
    # One hidden unit per network with a large negative bias is dead for every sample: no
    # gradient may reach its incoming weights or bias.
    x, ws, bs = _params(torch.float32, seed=2)
    with torch.no_grad():
        bs[0][:, 0] = -100.0
    stacked_relu_mlp(x, ws, bs).sum().backward()
    assert torch.equal(ws[0].grad[:, 0], torch.zeros(N, IN))
    assert torch.equal(bs[0].grad[:, 0], torch.zeros(N))
    assert bool((ws[1].grad[:, :, 0] == 0).all())  # the dead unit's output feeds nothing


def test_refuses_mismatched_layers_and_autocast():
    x, ws, bs = _params(torch.float32)
    with pytest.raises(ValueError, match="equally long and non-empty, got 3 weights and 2"):
        stacked_relu_mlp(x, ws, bs[:2])
    with pytest.raises(ValueError, match="autocast is enabled"), torch.autocast(
        "cpu", dtype=torch.bfloat16
    ):
        stacked_relu_mlp(x, ws, bs)


def _critic_plan(activation=nn.ReLU):
    torch.manual_seed(0)
    critic = make_quantile_critic(IN - 2, 2, OUT, num_cells=[16, 16])
    if activation is not nn.ReLU:
        critic.module[1] = activation()
    params = TensorDict.from_modules(*[critic] * N, as_module=False).clone()
    params = params.apply(lambda t: t + 0.1 * torch.randn_like(t))
    return critic, params, stacked_mlp_plan(critic, params)


def test_plan_uses_the_fused_node_for_relu_critics_and_not_otherwise():
    _, _, plan = _critic_plan()
    assert plan.fused
    _, _, plan = _critic_plan(nn.Tanh)
    assert plan is not None and not plan.fused


def test_plan_outputs_match_the_module_fused_and_under_bf16_autocast():
    critic, params, plan = _critic_plan()
    td = TensorDict({"observation": torch.randn(B, IN - 2), "action": torch.rand(B, 2)}, [B])
    want = []
    for p in params.unbind(0):
        with p.to_module(critic):
            want.append(critic(td.clone())["state_action_value"])
    want = torch.stack(want)
    torch.testing.assert_close(plan(td, params), want, rtol=1e-6, atol=1e-6)
    if bf16_support("cpu")[0]:
        # Under autocast the plan keeps the plain chain (autocast casts its products).
        with torch.autocast("cpu", dtype=torch.bfloat16):
            got = plan(td, params)
        assert got.dtype == torch.float32
        torch.testing.assert_close(got, want, rtol=0.05, atol=0.05)
