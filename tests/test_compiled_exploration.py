"""``compile=True`` (``collector.compile_policy=true``): the compiled exploration shift computes
what eager mode does, reads the live critics and λ without compiling again, and is refused
where there is nothing it could compile."""

import pickle

import pytest
import torch
from autograd_critics import AutogradCritics
from conftest import coxq_loss_of
from tensordict import TensorDict
from torch._dynamo.utils import counters
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from coxq_torchrl.modules import COXExplorationModule
from coxq_torchrl.objectives import cost_cvar

OBS, ACT, M, N, B = 3, 2, 5, 2, 16
FLOATS = ("action", "loc", "scale", ("cox", "eta"), ("cox", "shift_norm"))
FLAGS = (("cox", "cap_violated"), ("cox", "mgda_active"))


def _setup(q_cost_limit: float = 1.0):
    loss = coxq_loss_of(obs_dim=OBS, spec=Bounded(-1, 1, (ACT,)), q_cost_limit=q_cost_limit,
                        num_qvalue_nets=N, num_quantiles=M, cvar_fraction=0.4, lambda_init=0.5)
    with torch.no_grad():  # costs above 0, as a cost critic learns them
        loss.cost_qvalue_network_params["module", "2", "bias"].add_(2.0)
    return loss.actor_network, loss


def _states() -> TensorDict:
    g = torch.Generator().manual_seed(1)
    return TensorDict(observation=torch.randn(B, OBS, generator=g) * 3,
                      cox_delta=torch.rand(B, 1, generator=g) * 2, batch_size=[B])


def _split_setup():
    """Actor and loss whose cost limit is the median of Q_c^CVaR over :func:`_states`, so that
    the cap is violated on about half of them (both branches of the direction are taken)."""
    actor, loss = _setup()
    td = _states()
    with torch.no_grad():
        loc = actor.get_dist_params(td.clone())["loc"]
        q_c = loss.critic_quantiles(td, torch.tanh(loc), signal="cost")
    return _setup(q_cost_limit=float(cost_cvar(q_c, 0.4).median()))


def _run(policy, td, seed=3):
    torch.manual_seed(seed)  # the same sampling noise for both
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        return policy(td.clone())


def _assert_same(compiled, eager):
    for key in FLOATS:
        torch.testing.assert_close(compiled[key], eager[key], rtol=1e-4, atol=1e-5, msg=str(key))
    for key in FLAGS:
        assert torch.equal(compiled[key], eager[key]), key


@pytest.mark.parametrize("mode", ["optimistic", "cox"])
def test_compiled_shift_matches_eager(mode):
    actor, loss = _split_setup()
    eager = COXExplorationModule(actor, loss, mode=mode, delta=0.7)
    compiled = COXExplorationModule(actor, loss, mode=mode, delta=0.7, compile=True)
    td = _states()
    _run(compiled, td)  # the first call runs eagerly, the second compiles
    out_e, out_c = _run(eager, td), _run(compiled, td)
    _assert_same(out_c, out_e)
    violated = out_e["cox", "cap_violated"]
    assert violated.any() and not violated.all()  # both branches
    if mode == "cox":
        assert out_e["cox", "mgda_active"].any()  # the projection was taken somewhere
        assert (out_e["cox", "shift_norm"] <= td["cox_delta"] * (1 + 1e-5)).all()
    assert out_c["cox", "shift_norm"].abs().sum() > 0


def test_compiled_policy_reads_the_live_critics_and_multiplier_without_recompiling():
    actor, loss = _split_setup()
    eager = COXExplorationModule(actor, loss, mode="cox", delta=0.7)
    compiled = COXExplorationModule(actor, loss, mode="cox", delta=0.7, compile=True)
    td = _states()
    _run(compiled, td)  # the first call runs eagerly, the second compiles
    before = _run(compiled, td)
    graphs = counters["stats"]["unique_graphs"]
    with torch.no_grad():  # what optimiser steps do: in place
        loss.qvalue_network_params["module", "2", "bias"].add_(0.3)
        loss.cost_qvalue_network_params["module", "0", "weight"].mul_(1.5)
        loss.lagrange.param.add_(1.0)
    after_e, after_c = _run(eager, td), _run(compiled, td)
    _assert_same(after_c, after_e)
    assert not torch.equal(after_c["action"], before["action"])
    assert counters["stats"]["unique_graphs"] == graphs  # no second compilation
    calls = []
    kernel = compiled._compiled
    compiled.__dict__["_compiled"] = lambda *args: calls.append(1) or kernel(*args)
    _run(compiled, td)
    assert calls == [1]  # these calls ran the compiled graph


def test_compile_is_refused_where_the_gradients_go_through_autograd():
    actor, loss = _setup()
    with pytest.raises(ValueError, match=r"compile=True compiles the hand-written gradients"):
        COXExplorationModule(actor, AutogradCritics(loss), mode="cox", compile=True)
    with pytest.raises(ValueError, match=r"compile must be a bool, got 'yes'"):
        COXExplorationModule(actor, loss, mode="cox", compile="yes")


def test_the_compiled_function_is_not_part_of_the_pickled_state():
    actor, loss = _setup()
    policy = COXExplorationModule(actor, loss, mode="cox", compile=True)
    assert policy._compiled is not None and policy.compile_shift
    assert callable(policy.compile)  # nn.Module.compile, not shadowed by the option
    assert policy.__getstate__()["_compiled"] is None
    copy = pickle.loads(pickle.dumps(policy))  # a collector worker's copy compiles its own
    assert copy._compiled is not None and copy._compiled is not policy._compiled
    assert COXExplorationModule(actor, loss, mode="none", compile=True)._compiled is None
