"""The hand-written VJP of stacked ReLU-MLP critic ensembles against autograd, in float64."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.modules import MLP, ValueOperator

from coxq_torchrl.kernels import EnsembleVJP, stacked_mlp_plan
from coxq_torchrl.modules import make_quantile_critic

OBS, ACT, M, N, B = 5, 3, 7, 4, 6


def ensemble(cells, activation=nn.ReLU, n=N, in_keys=("observation", "action")):
    critics = [
        ValueOperator(MLP(in_features=OBS + ACT, out_features=M, num_cells=cells,
                          activation_class=activation), in_keys=list(in_keys))
        for _ in range(n)
    ]
    params = torch.stack([TensorDict.from_module(c) for c in critics]).detach()
    params = params.apply(lambda t: t.double())
    return critics[0], params


def autograd_vjp(critic, params, obs, action, cotangent):
    """``Σ_n Σ_c`` ... per cotangent c, by autograd through ``torch.func.functional_call``."""
    grads = []
    for c in range(cotangent.shape[1]):
        a = action.clone().requires_grad_(True)
        total = 0.0
        for n in range(params.shape[0]):
            with params[n].to_module(critic):
                q = critic(TensorDict(observation=obs, action=a, batch_size=obs.shape[:-1]))
            total = total + (q["state_action_value"] * cotangent[n, c]).sum()
        (g,) = torch.autograd.grad(total, a)
        grads.append(g)
    return torch.stack(grads)


@pytest.mark.parametrize("cells", [[16, 16], [9], [], [8, 8, 8]])
@pytest.mark.parametrize("batch", [(B,), (), (2, 3)])
def test_vjp_matches_autograd_on_random_inputs(cells, batch):
    gen = torch.Generator().manual_seed(len(cells) + len(batch))
    critic, params = ensemble(cells)
    vjp = EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "action")
    assert vjp is not None
    obs = torch.randn(*batch, OBS, dtype=torch.float64, generator=gen)
    action = torch.randn(*batch, ACT, dtype=torch.float64, generator=gen)
    td = TensorDict(observation=obs, batch_size=batch)
    q, cache = vjp.forward(td, action, params)
    # The forward is the plan's own: the very quantiles critic_quantiles reads.
    plan = stacked_mlp_plan(critic, params)
    expected_q = plan(td.clone().set("action", action), params, detach=True)
    assert torch.equal(q, expected_q)
    cotangent = torch.randn(N, 3, *batch, M, dtype=torch.float64, generator=gen)
    got = vjp.backward(cache, cotangent)
    assert got.shape == (3, *batch, ACT)
    torch.testing.assert_close(
        got, autograd_vjp(critic, params, obs, action, cotangent), rtol=1e-12, atol=1e-12
    )


def test_action_first_in_the_inputs():
    critic, params = ensemble([8], in_keys=("action", "observation"))
    vjp = EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "action")
    obs, action = torch.randn(B, OBS, dtype=torch.float64), torch.randn(B, ACT, dtype=torch.float64)
    _, cache = vjp.forward(TensorDict(observation=obs, batch_size=[B]), action, params)
    cotangent = torch.randn(N, 1, B, M, dtype=torch.float64)
    # The critic reads cat(action, obs): its action columns are the first ACT inputs.
    a = action.clone().requires_grad_(True)
    x = torch.cat([a, obs], -1)
    total = 0.0
    for n in range(N):
        w0, b0 = params[n]["module", "0", "weight"], params[n]["module", "0", "bias"]
        w2, b2 = params[n]["module", "2", "weight"], params[n]["module", "2", "bias"]
        total = total + ((torch.relu(x @ w0.T + b0) @ w2.T + b2) * cotangent[n, 0]).sum()
    (expected,) = torch.autograd.grad(total, a)
    torch.testing.assert_close(vjp.backward(cache, cotangent)[0], expected, rtol=1e-12, atol=0)


def test_not_a_relu_mlp_gives_none():
    critic, params = ensemble([8], activation=nn.Tanh)
    assert EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "action") is None
    critic, params = ensemble([8])
    assert EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "other_action") is None
    assert EnsembleVJP.from_plan(None, "action") is None


def test_reads_the_parameters_live():
    critic = make_quantile_critic(OBS, ACT, M, num_cells=[8])
    params = torch.stack([TensorDict.from_module(critic)] * 2).clone().detach()
    vjp = EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "action")
    td = TensorDict(observation=torch.randn(B, OBS), batch_size=[B])
    action = torch.randn(B, ACT)
    before, _ = vjp.forward(td, action, params)
    params["module", "2", "bias"].add_(1.0)  # in place, as an optimiser step
    after, _ = vjp.forward(td, action, params)
    torch.testing.assert_close(after, before + 1.0)
    other = params.clone()
    other["module", "2", "bias"].add_(1.0)  # another TensorDict is read afresh
    torch.testing.assert_close(vjp.forward(td, action, other)[0], before + 2.0)


def test_follows_a_parameter_whose_storage_was_swapped():
    # Module.to() and friends rebind ``param.data``: the cached views must not go stale.
    critic = make_quantile_critic(OBS, ACT, M, num_cells=[8])
    params = torch.stack([TensorDict.from_module(critic)] * 2).clone()
    params = params.apply(lambda t: torch.nn.Parameter(t.detach()))
    vjp = EnsembleVJP.from_plan(stacked_mlp_plan(critic, params), "action")
    td = TensorDict(observation=torch.randn(B, OBS), batch_size=[B])
    action = torch.randn(B, ACT)
    before, _ = vjp.forward(td, action, params)
    bias = params["module", "2", "bias"]
    weight = params["module", "0", "weight"]
    bias.data = bias.data + 1.0
    weight.data = weight.data.clone()
    torch.testing.assert_close(vjp.forward(td, action, params)[0], before + 1.0)
