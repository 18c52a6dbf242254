"""``optim.compile=true``: the compiled update computes what the eager one does, and inductor's
graph keeps no bool masks for the backward (slow to write and read on the CPU)."""

from collections import Counter
from types import SimpleNamespace

import pytest
import torch
from small_update import grads, small_loss, transitions
from tensordict import TensorDict
from torch._dynamo.utils import counters
from torch.fx.experimental.proxy_tensor import make_fx
from torch.utils.checkpoint import CheckpointPolicy

from coxq_torchrl.kernels import _numpy_sort
from coxq_torchrl.objectives import TQCCostLoss
from coxq_torchrl.trainers.compile_options import RecomputeBoolMasks, inductor_options
from coxq_torchrl.trainers.update_step import make_grad_step

OBS, ACT, M, B = 3, 1, 5, 32  # one action: as the speed-limit tasks (spec bounds broadcast)


def _loss() -> TQCCostLoss:
    return small_loss(OBS, ACT, M)


def _batch(seed: int) -> TensorDict:
    return transitions(B, OBS, ACT, seed, terminated=0.1)


_grads = grads


# ---------------------------------------------------------------- the joint-graph pass


def test_recompute_bool_masks_tags_only_bool_comparisons():
    def f(x, n):
        relu = x.clamp_min(0)
        return torch.where(relu <= 0, 0.0, relu * 2), (n > 1).float(), x.sum() > 0

    gm = make_fx(f, tracing_mode="fake")(torch.randn(4), torch.arange(4))
    assert RecomputeBoolMasks()(gm.graph) == 3  # le on floats, gt on ints, gt on a scalar
    tags = {n.name: n.meta.get("recompute") for n in gm.graph.nodes if n.op == "call_function"}
    assert {k for k, v in tags.items() if v == CheckpointPolicy.MUST_RECOMPUTE} == {
        "le", "gt", "gt_1"}
    assert tags["clamp_min"] is None and tags["mul"] is None and tags["where"] is None
    assert RecomputeBoolMasks().uuid() == RecomputeBoolMasks().uuid()
    assert isinstance(inductor_options()["joint_custom_post_pass"], RecomputeBoolMasks)


# ---------------------------------------------------------------- compiled against eager


@pytest.fixture(scope="module")
def eager_and_compiled():
    """Two identical losses; three gradient steps of each (eager, compiled) on the same batches
    and random draws; the compiled one records the dtypes its backward keeps, the graphs
    Dynamo compiled and the sorts NumPy ran inside them."""
    eager_loss, compiled_loss = _loss(), _loss()
    eager, compiled = make_grad_step(eager_loss), make_grad_step(compiled_loss, compile=True)
    saved: list[torch.dtype] = []
    numpy_sorts = []
    real_sort = _numpy_sort.np.sort

    def counting_sort(*args, **kwargs):
        numpy_sorts.append(args[0].shape)
        return real_sort(*args, **kwargs)

    def pack(t):
        saved.append(t.dtype)
        return t

    runs = {"eager": [], "compiled": []}
    counters.clear()
    mp = pytest.MonkeyPatch()
    mp.setattr(_numpy_sort, "np", SimpleNamespace(sort=counting_sort))  # the custom op's only
    for i in range(3):
        batch = _batch(i)
        for name, step, loss in (("eager", eager, eager_loss),
                                 ("compiled", compiled, compiled_loss)):
            torch.manual_seed(100 + i)
            if name == "compiled":
                with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
                    out = step(batch)
            else:
                out = step(batch)
            runs[name].append((out, _grads(loss)))
            loss.zero_grad(set_to_none=True)
    mp.undo()
    return runs, Counter(saved), dict(counters["stats"]), numpy_sorts


def test_compiled_step_gives_the_eager_losses_and_gradients(eager_and_compiled):
    runs, *_ = eager_and_compiled
    for (out_e, grads_e), (out_c, grads_c) in zip(runs["eager"], runs["compiled"], strict=True):
        assert set(out_e.keys()) == set(out_c.keys())
        for key in out_e.keys():
            torch.testing.assert_close(out_c[key], out_e[key], rtol=1e-5, atol=1e-6, msg=key)
        assert grads_e.keys() == grads_c.keys() and len(grads_e) > 10
        for name, g in grads_e.items():
            torch.testing.assert_close(grads_c[name], g, rtol=1e-4, atol=1e-6, msg=name)


def test_compiled_backward_keeps_no_bool_masks(eager_and_compiled):
    # Without RecomputeBoolMasks, the partitioner keeps one bool mask per ReLU (8 per step here).
    _, saved, *_ = eager_and_compiled
    assert saved[torch.float32] > 0
    assert torch.bool not in saved, saved


def test_compiled_step_compiles_one_graph_once(eager_and_compiled):
    # The first call runs eagerly (TorchRL's lazily created loss state), so the next calls
    # reuse one graph: no graph break at backward, no recompilation on changed guards.
    _, _, stats, _ = eager_and_compiled
    assert stats.get("unique_graphs") == 1, stats


def test_compiled_graph_sorts_target_atoms_with_numpy(eager_and_compiled):
    # Two compiled steps x (reward, cost) pools of 2 critics x 5 quantiles per sample.
    *_, numpy_sorts = eager_and_compiled
    assert numpy_sorts == [(B, 2 * M)] * 4
