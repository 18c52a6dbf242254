"""The update's fast paths: bf16 autocast, CUDA-graph wrapping and refusals, fused optimisers,
the foreach target update, float32 network outputs, and the update benchmark's dry run."""

import copy
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from small_update import grads, small_loss, transitions
from tensordict.nn import CudaGraphModule
from torchrl.modules import MLP
from torchrl.objectives import SoftUpdate

from coxq_torchrl.modules.networks import Float32OutputMLP
from coxq_torchrl.objectives import quantile_huber_loss, quantile_huber_loss_pairwise
from coxq_torchrl.trainers import builders, update_step
from coxq_torchrl.trainers.update_step import make_grad_step
from coxq_torchrl.utils import devices
from coxq_torchrl.utils.devices import bf16_support, check_update_options

REPO = Path(__file__).resolve().parents[1]
OBS, ACT, M = 4, 2, 5
HAS_BF16 = bf16_support("cpu")[0]


def _loss(seed=0):
    return small_loss(OBS, ACT, M, seed)


def _batch(b=16):
    return transitions(b, OBS, ACT, seed=1)


_grads = grads


# ---------------------------------------------------------------- refusals


def test_cudagraphs_on_cpu_is_refused_naming_the_key():
    with pytest.raises(ValueError, match=r"optim\.cudagraphs=true needs device=cuda.*'cpu'"):
        check_update_options("fp32", True, "cpu")
    with pytest.raises(ValueError, match=r"optim\.cudagraphs"):
        make_grad_step(_loss(), cudagraphs=True, device="cpu")


def test_unknown_precision_is_refused():
    with pytest.raises(ValueError, match=r"optim\.precision must be one of .*'fp16'"):
        check_update_options("fp16", False, "cpu")


def test_bf16_refused_on_a_cpu_without_bf16_units(monkeypatch):
    monkeypatch.setattr(devices, "_cpu_flags", lambda: frozenset({"avx2", "avx512f"}))
    ok, why = bf16_support("cpu")
    assert not ok and "bf16 flags none" in why
    with pytest.raises(ValueError, match=r"optim\.precision=bf16 .*no native bf16.*amx_bf16"):
        check_update_options("bf16", False, "cpu")


def test_bf16_accepted_with_amx(monkeypatch):
    monkeypatch.setattr(devices, "_cpu_flags", lambda: frozenset({"amx_bf16", "avx2"}))
    ok, why = bf16_support("cpu")
    assert ok and "amx_bf16" in why
    check_update_options("bf16", False, "cpu")  # no error


def test_trainer_config_refuses_cudagraphs_on_cpu(tmp_path):
    from toy_run import compose_config

    from coxq_torchrl.trainers import Trainer

    cfg = compose_config("env=ToyHazard-v0", "frames=200", "collector.warmup_frames=50",
                         "optim.batch_size=16", "eval.every_frames=0", "logger.backend=",
                         "progress_bar=false", "algo.hidden=[8,8]", "optim.cudagraphs=true")
    with pytest.raises(ValueError, match=r"optim\.cudagraphs=true needs device=cuda"):
        Trainer(cfg, tmp_path)


# ---------------------------------------------------------------- CUDA graph wrapper


def test_cudagraph_wrapper_builds_and_passes_through_without_cuda(monkeypatch):
    # Without CUDA, CudaGraphModule runs the function as it is: the wrapped step must give the
    # eager step's gradients. (Capture and replay themselves need a GPU.)
    monkeypatch.setattr(update_step, "check_update_options", lambda *a: None)
    a, b = _loss(), _loss()
    batch = _batch()
    eager = make_grad_step(a)
    wrapped = make_grad_step(b, cudagraphs=True, device="cpu")
    assert isinstance(wrapped, CudaGraphModule)
    torch.manual_seed(5)
    out_a = eager(batch)
    torch.manual_seed(5)
    out_b = wrapped(batch)
    torch.testing.assert_close(out_a["loss_qvalue"], out_b["loss_qvalue"])
    ga, gb = _grads(a), _grads(b)
    assert ga.keys() == gb.keys() and ga
    for name in ga:
        torch.testing.assert_close(ga[name], gb[name])


# ---------------------------------------------------------------- bf16


@pytest.mark.skipif(not HAS_BF16, reason="this CPU has no bf16 matrix units")
def test_bf16_step_keeps_float32_weights_grads_and_losses_close_to_fp32():
    a, b = _loss(), _loss()
    batch = _batch(64)
    torch.manual_seed(3)
    out32 = make_grad_step(a)(batch)
    torch.manual_seed(3)
    out16 = make_grad_step(b, precision="bf16", device="cpu")(batch)
    for key in ("loss_qvalue", "loss_cost_qvalue", "loss_actor", "loss_alpha"):
        assert out16[key].dtype == torch.float32
        torch.testing.assert_close(out16[key], out32[key], rtol=5e-2, atol=5e-2)
    # the matrix products did run in bf16: the losses are not bit-identical
    assert not torch.equal(out16["loss_qvalue"], out32["loss_qvalue"])
    g32, g16 = _grads(a), _grads(b)
    assert g32.keys() == g16.keys()
    for name, g in g16.items():
        assert g.dtype == torch.float32, name
    for p in b.parameters():
        assert p.dtype == torch.float32


def test_float32_output_mlp_under_autocast_and_same_state_dict():
    torch.manual_seed(0)
    plain = MLP(in_features=3, out_features=2, num_cells=[4])
    torch.manual_seed(0)
    cast = Float32OutputMLP(in_features=3, out_features=2, num_cells=[4])
    assert plain.state_dict().keys() == cast.state_dict().keys()
    x = torch.randn(5, 3)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert plain(x).dtype == torch.bfloat16
        assert cast(x).dtype == torch.float32
    torch.testing.assert_close(cast(x), plain(x), rtol=0, atol=0)


def test_quantile_loss_of_bf16_predictions_is_float32_with_bf16_gradient():
    pred = torch.tensor([[[0.0, 1.0]]], dtype=torch.bfloat16, requires_grad=True)
    target = torch.tensor([[0.5]])
    loss = quantile_huber_loss(pred, target)
    assert loss.dtype == torch.float32
    # τ = (.25, .75), δ = (.5, -.5): (.25·.125 + .25·.125) / 2 = .03125 (exact in bf16 inputs)
    torch.testing.assert_close(loss, torch.tensor([[0.03125]]), rtol=0, atol=1e-7)
    loss.sum().backward()
    assert pred.grad.dtype == torch.bfloat16
    ref = pred.detach().float().requires_grad_(True)
    quantile_huber_loss_pairwise(ref, target).sum().backward()
    torch.testing.assert_close(pred.grad.float(), ref.grad, rtol=1e-2, atol=1e-3)


# ---------------------------------------------------------------- optimisers, target update


def test_optimizers_are_fused_adam_per_group():
    loss = _loss()
    cfg = {"optim": {"lr_actor": 1e-3, "lr_critic": 2e-3, "lr_alpha": 3e-3, "lr_lambda": 4e-3}}
    opts = builders.make_optimizers(cfg, loss)
    assert set(opts) == {"actor", "critic", "alpha", "lambda"}
    for opt in opts.values():
        assert isinstance(opt, torch.optim.Adam) and opt.defaults["fused"] is True
    assert opts["lambda"].param_groups[0]["lr"] == 4e-3


def test_fused_adam_steps_like_the_default_adam():
    # Same update as the per-tensor loop (the default on the CPU), to float tolerance.
    loss_a, loss_b = _loss(), _loss()
    batch = _batch()
    cfg = {"optim": {"lr_actor": 1e-3, "lr_critic": 1e-3, "lr_alpha": 1e-3, "lr_lambda": 1e-3}}
    fused = builders.make_optimizers(cfg, loss_a)
    plain = {
        k: torch.optim.Adam([p for g in o.param_groups for p in g["params"]],
                            lr=o.param_groups[0]["lr"])
        for k, o in builders.make_optimizers(cfg, loss_b).items()
    }
    for _ in range(3):
        for loss, opts in ((loss_a, fused), (loss_b, plain)):
            torch.manual_seed(0)
            make_grad_step(loss)(batch)
            for opt in opts.values():
                opt.step()
                opt.zero_grad(set_to_none=True)
    for (name, pa), pb in zip(loss_a.named_parameters(), loss_b.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6, msg=name)


def test_foreach_soft_update_equals_softupdate():
    a = _loss()
    b = copy.deepcopy(a)
    plain, fused = SoftUpdate(a, tau=0.25), builders.ForeachSoftUpdate(b, tau=0.25)
    with torch.no_grad():  # after the updaters' init (which copies online into target)
        for loss in (a, b):
            for p in loss.qvalue_network_params.values(True, True):
                p.add_(1.0)
    before = a.target_qvalue_network_params.clone()
    plain.step()
    fused.step()
    for key in a.state_dict():
        assert torch.equal(a.state_dict()[key], b.state_dict()[key]), key
    # θ' ← θ' + τ(θ − θ') moved the target a quarter of the way to the shifted online weights
    online = a.qvalue_network_params
    moved = a.target_qvalue_network_params
    for k in moved.keys(True, True):
        torch.testing.assert_close(moved[k], before[k] + 0.25 * (online[k] - before[k]))


# ---------------------------------------------------------------- benchmark script


def test_bench_loss_update_dry_run_builds_every_cpu_mode():
    out = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_loss_update.py"), "--dry-run",
         "--modes", "eager,cudagraphs,bf16,torchrl_tqc,authors"],
        capture_output=True, text=True, check=True, timeout=300,
        env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
    ).stdout
    assert "size tiny (dry run)" in out and "torch threads 1" in out
    for mode in ("floor", "eager", "torchrl_tqc", "authors"):
        assert any(line.split()[:1] == [mode] for line in out.splitlines()), mode
    assert "cudagraphs               skipped: CUDA graphs need --device cuda" in out
    assert ("bf16" in out) and "authors / ours" in out


def test_bench_loss_update_rejects_unknown_mode():
    res = subprocess.run(
        [sys.executable, str(REPO / "benchmarks" / "bench_loss_update.py"), "--dry-run",
         "--modes", "eager,fp16"],
        capture_output=True, text=True, timeout=120,
        env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
    )
    assert res.returncode == 2 and "--modes: unknown ['fp16']" in res.stderr
