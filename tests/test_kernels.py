"""The hand-written kernels against their plain-autograd reference paths, selected by
``coxq_torchrl.kernels``' one switch: one update's losses and gradients, and the exploration
shift, agree at float32 tolerance; and each path runs what it says (the other's code is never
called)."""

import pytest
import torch
from conftest import coxq_loss_of, safe_batch_of
from tensordict import TensorDict
from torchrl.data import Bounded

from coxq_torchrl import kernels
from coxq_torchrl.kernels import quantile as kernel_quantile
from coxq_torchrl.kernels import stacked_mlp as kernel_stacked_mlp
from coxq_torchrl.kernels import switch
from coxq_torchrl.kernels.ensemble_vjp import EnsembleVJP
from coxq_torchrl.modules import COXExplorationModule
from coxq_torchrl.objectives import CALLoss, SACLagLoss, TQCCostLoss

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

OBS, ACT, B = 5, 3, 48
# float32: the reference multiplies in another order (vmap's addmm, pairwise sums in float32).
TOL = dict(rtol=2e-5, atol=2e-6)


# Each loss with its own default λ (TQCCostLoss's and SACLagLoss's 1.0, CALLoss's 0.6931).
KINDS = {
    "sac_lag": (SACLagLoss, dict(lambda_init=1.0)),
    "cal": (CALLoss, dict(lambda_init=0.6931, num_cost_qvalue_nets=3)),
    "tqc": (TQCCostLoss, dict(lambda_init=1.0, num_qvalue_nets=3, num_quantiles=8,
                              bottom_cost_quantiles_to_drop_per_net=2)),
}


def _loss(kind: str):
    cls, options = KINDS[kind]
    loss = coxq_loss_of(cls, obs_dim=OBS, spec=Bounded(-1, 1, (ACT,)), hidden=[32, 32],
                        gamma=0.95, q_cost_limit=0.3, **options)
    return loss.actor_network, loss


def _batch(seed: int = 1) -> TensorDict:
    return safe_batch_of(B, seed, OBS, ACT, cost_rate=0.4, terminated=0.2)


def _update(loss, batch):
    """The loss outputs and every parameter's gradient of one update (fixed draws)."""
    loss.zero_grad(set_to_none=True)
    torch.manual_seed(3)
    out = loss(batch)
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    grads = {n: p.grad.clone() for n, p in loss.named_parameters() if p.grad is not None}
    return out.detach(), grads


@pytest.fixture
def spies(monkeypatch):
    """Counts of the kernels' calls: the closed-form loss, NumPy's sort of the pooled atoms,
    the fused MLP and the ensemble VJP's forward."""
    calls = dict.fromkeys(("closed_form", "sort", "fused_mlp", "vjp"), 0)

    def counting(name, fn):
        def wrapper(*args, **kwargs):
            calls[name] += 1
            return fn(*args, **kwargs)
        return wrapper

    monkeypatch.setattr(kernel_quantile, "quantile_huber_loss_closed_form",
                        counting("closed_form", kernel_quantile.quantile_huber_loss_closed_form))
    monkeypatch.setattr(kernel_quantile, "sorted_last",
                        counting("sort", kernel_quantile.sorted_last))
    monkeypatch.setattr(kernel_stacked_mlp, "stacked_relu_mlp",
                        counting("fused_mlp", kernel_stacked_mlp.stacked_relu_mlp))
    monkeypatch.setattr(EnsembleVJP, "run_forward",
                        staticmethod(counting("vjp", EnsembleVJP.run_forward)))
    return calls


@pytest.mark.parametrize("kind", ["tqc", "sac_lag", "cal"])
def test_one_update_matches_the_reference_path(kind, spies):
    _, loss = _loss(kind)
    batch = _batch()
    fast_out, fast_grads = _update(loss, batch)
    assert spies["fused_mlp"] > 0 and (kind != "tqc" or spies["closed_form"] > 0)
    assert kind != "tqc" or spies["sort"] > 0
    counted = dict(spies)
    with kernels.use_kernels(False):
        ref_out, ref_grads = _update(loss, batch)
    assert spies == counted  # the reference path ran none of the kernels
    assert kernels.enabled()
    assert set(fast_out.keys()) == set(ref_out.keys())
    for key in fast_out.keys():
        torch.testing.assert_close(fast_out[key], ref_out[key], **TOL, msg=key)
    assert fast_grads.keys() == ref_grads.keys() and len(fast_grads) > 0
    for name in fast_grads:
        torch.testing.assert_close(fast_grads[name], ref_grads[name], **TOL, msg=name)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "cox"},
        {"mode": "optimistic"},
        {"mode": "cox", "mgda": "always", "rising_step": "zero", "cost_lb_tail": "lower"},
        {"mode": "cox", "bounds_std": "sample", "reward_ub_spread": "per_slot",
         "cap_bound": "mean", "rectify": "alm"},
    ],
)
def test_exploration_shift_matches_the_reference_path(kwargs, spies):
    actor, loss = _loss("tqc")
    policy = COXExplorationModule(actor, loss, delta=0.8, **kwargs)
    td = TensorDict(observation=torch.randn(64, OBS) * 2, batch_size=[64])
    loc, fast, scale = policy.shifted_loc(td)
    assert spies["vjp"] > 0
    counted = dict(spies)
    with kernels.use_kernels(False):
        ref_loc, reference, ref_scale = policy.shifted_loc(td)
    assert spies == counted
    assert torch.equal(loc, ref_loc) and torch.equal(scale, ref_scale)
    assert not torch.equal(fast, loc)  # the states are shifted
    torch.testing.assert_close(fast, reference, rtol=1e-4, atol=1e-5)


def test_switch_state_and_errors(monkeypatch):
    assert kernels.enabled()
    with pytest.raises(ValueError, match=r"kernels.set_enabled takes a bool, got 0"):
        kernels.set_enabled(0)
    with pytest.raises(RuntimeError, match="inside"), kernels.use_kernels(False):
        assert not kernels.enabled()
        raise RuntimeError("inside")
    assert kernels.enabled()  # restored on the way out of an error too
    assert switch._from_environment(None) is True
    assert switch._from_environment("1") is True and switch._from_environment("0") is False
    with pytest.raises(ValueError, match=r"COXQ_TORCHRL_KERNELS must be '1' .* or '0' .*"
                                         r"got 'off'"):
        switch._from_environment("off")
