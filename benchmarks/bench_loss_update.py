"""Time one full update: ours (eager, compiled, CUDA graph, bf16), TorchRL's TQCLoss, the
authors'-style update, and the matrix-product floor, in one process, interleaved.

One update = targets + critic losses + actor + α + λ, backward, the optimiser steps and the
Polyak target update, exactly as the trainer runs it (``make_grad_step``, fused Adam per
group, ``ForeachSoftUpdate``, the ``policy_delay`` schedule). Sizes (``--size``):

* ``velocity`` (default): 5 reward + 5 cost critics x 25 quantiles (drop 2 / 5 per net),
  256x256 MLPs, batch 256, obs 17, act 6, policy delay 1;
* ``navigation``: the authors' navigation default, 5 + 5 critics x 32 quantiles, no
  truncation, 256x256, batch 256, obs 60, act 2, policy delay 2;
* ``speed_limit``: ``preset=speed_limit`` on SpeedLimit1D-v0, 2 + 2 critics x 25 quantiles
  (drop 2 / 5 per net), 64x64, batch 128, obs 1, act 1, policy delay 1: small enough that
  per-call overhead, not the matrix products, sets the time.

Modes (``--modes``, comma list): ``eager``, ``compiled`` (``optim.compile=true``),
``cudagraphs`` (``optim.cudagraphs=true``, CUDA only), ``bf16`` (``optim.precision=bf16``),
``torchrl_tqc`` / ``torchrl_tqc_compiled`` (TorchRL's TQCLoss with the reward critics only,
SoftUpdate, one default Adam per group, as TorchRL's example script), ``authors``
(``authors_style_update.py``). ``floor`` always runs: the update's matrix products alone (the
same GEMMs as batched matmuls over the ensembles: forward, input and weight gradients), fp32.

Each of ``--repeats`` rounds times ``--iters`` updates of every mode in turn; printed are the
median over rounds of the mean time per update, and ratios.

    python benchmarks/bench_loss_update.py [--device cpu|cuda] [--modes eager,compiled,...]
        [--repeats 5] [--iters 10] [--size velocity|navigation|speed_limit] [--threads 1]
        [--malloc retain|default] [--dry-run]

``--malloc retain`` (the default) first fixes glibc's malloc thresholds
(:func:`coxq_torchrl.utils.retain_freed_memory`). Without it the same eager update measured
65.5 ms alone in a process and 53.5 ms after TorchRL's TQC mode had run in that process (the
difference: page faults on fresh 1.3 MB activations). The trainer's update measured 0-4 faults
per update, so the fixed setting is the trainer's case.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate, TQCLoss

sys.path.insert(0, str(Path(__file__).resolve().parent))
from authors_style_update import authors_style_update  # noqa: E402

from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor  # noqa: E402
from coxq_torchrl.objectives import TQCCostLoss  # noqa: E402
from coxq_torchrl.trainers.builders import ForeachSoftUpdate, make_optimizers  # noqa: E402
from coxq_torchrl.trainers.update_step import make_grad_step  # noqa: E402
from coxq_torchrl.utils import retain_freed_memory  # noqa: E402
from coxq_torchrl.utils.devices import bf16_support  # noqa: E402

MALLOC_CHOICES = ("retain", "default")
MALLOC_HELP = (
    "retain (default): fix glibc's trim and mmap thresholds before timing "
    "(coxq_torchrl.utils.retain_freed_memory), so that fresh tensors do not page-fault and a "
    "mode's time does not depend on what the process allocated before it; default: leave "
    "glibc's adaptive thresholds, as a plain Python process has them"
)


def set_malloc(choice: str) -> str:
    """Apply ``--malloc``; the words for the header line."""
    if choice == "retain":
        return "thresholds fixed" if retain_freed_memory() else "unchanged (no glibc)"
    return "glibc default"

MODES = (
    "eager", "compiled", "cudagraphs", "bf16", "torchrl_tqc", "torchrl_tqc_compiled", "authors",
)


@dataclass(frozen=True)
class Size:
    obs: int
    act: int
    n: int  # critics per signal
    m: int  # quantiles
    drop_r: int  # per net
    drop_c: int
    hidden: int
    batch: int
    policy_delay: int


SIZES = {
    "velocity": Size(17, 6, 5, 25, 2, 5, 256, 256, 1),
    "navigation": Size(60, 2, 5, 32, 0, 0, 256, 256, 2),
    "speed_limit": Size(1, 1, 2, 25, 2, 5, 64, 128, 1),
}
TINY = Size(5, 2, 2, 4, 1, 1, 16, 8, 2)


def make_batch(size: Size, device: torch.device) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    b = size.batch
    return TensorDict(
        {
            "observation": torch.randn(b, size.obs, generator=g),
            "action": torch.rand(b, size.act, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(b, size.obs, generator=g),
                "reward": torch.randn(b, 1, generator=g),
                "cost": (torch.rand(b, 1, generator=g) < 0.1).float(),
                "done": torch.zeros(b, 1, dtype=torch.bool),
                "terminated": torch.zeros(b, 1, dtype=torch.bool),
            },
        },
        batch_size=[b],
    ).to(device)


def ours(size: Size, device: torch.device, *, compile_: bool = False, precision: str = "fp32",
         cudagraphs: bool = False) -> Callable[[TensorDict], None]:
    """The trainer's update: TQCCostLoss, make_grad_step, fused Adam, ForeachSoftUpdate."""
    spec = Bounded(-1, 1, (size.act,), device=device)
    hidden = [size.hidden, size.hidden]
    loss = TQCCostLoss(
        make_tanh_normal_actor(size.obs, spec, num_cells=hidden),
        make_quantile_critic(size.obs, size.act, size.m, num_cells=hidden),
        make_quantile_critic(size.obs, size.act, size.m, num_cells=hidden),
        q_cost_limit=2.5, num_qvalue_nets=size.n, num_quantiles=size.m,
        top_quantiles_to_drop_per_net=size.drop_r,
        bottom_cost_quantiles_to_drop_per_net=size.drop_c,
        cvar_fraction=0.5, action_spec=spec,
    ).to(device)
    loss.make_value_estimator(gamma=0.99)
    updater = ForeachSoftUpdate(loss, tau=0.005)
    lrs = {"lr_actor": 3e-4, "lr_critic": 3e-4, "lr_alpha": 3e-4, "lr_lambda": 1e-5}
    opts = make_optimizers({"optim": lrs}, loss)
    grad_step = make_grad_step(loss, compile=compile_, precision=precision,
                               cudagraphs=cudagraphs, device=device)
    count = [0]

    def step(batch: TensorDict) -> None:
        grad_step(batch)
        count[0] += 1
        policy = count[0] % size.policy_delay == 0
        for name, opt in opts.items():
            if name == "critic" or policy:
                opt.step()
            opt.zero_grad(set_to_none=not cudagraphs)
        updater.step()
        loss.project_multiplier_()

    return step


def torchrl_tqc(size: Size, device: torch.device, compile_: bool) -> Callable[[TensorDict], None]:
    spec = Bounded(-1, 1, (size.act,), device=device)
    hidden = [size.hidden, size.hidden]
    loss = TQCLoss(make_tanh_normal_actor(size.obs, spec, num_cells=hidden),
                   make_quantile_critic(size.obs, size.act, size.m, num_cells=hidden),
                   num_qvalue_nets=size.n, top_quantiles_to_drop_per_net=size.drop_r).to(device)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    opts = [torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=3e-4),
            torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=3e-4),
            torch.optim.Adam([loss.log_alpha], lr=3e-4)]

    def grads(batch: TensorDict) -> None:
        out = loss(batch)
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()

    grad_fn = torch.compile(grads, dynamic=False) if compile_ else grads

    def step(batch: TensorDict) -> None:
        grad_fn(batch)
        for opt in opts:
            opt.step()
            opt.zero_grad(set_to_none=True)
        updater.step()

    return step


def floor_update(size: Size, device: torch.device) -> Callable[[TensorDict], None]:
    """Our update's GEMMs only, fp32: same shapes, same count, nothing else."""
    n, b, h = size.n, size.batch, size.hidden
    critic_layers = [(size.obs + size.act, h), (h, h), (h, size.m)]
    actor_layers = [(size.obs, h), (h, h), (h, 2 * size.act)]

    def weights(layers, k):
        return [torch.randn(k, i, o, device=device) * 0.01 for i, o in layers]

    w_critic, w_actor = weights(critic_layers, n), weights(actor_layers, 1)

    def fwd(ws, x):
        outs = [x]
        for w in ws:
            x = torch.bmm(x, w)
            outs.append(x)
        return outs

    def bwd(ws, outs, weight_grads: bool, input_grad_first: bool):
        g = torch.ones_like(outs[-1])
        for layer in reversed(range(len(ws))):
            if weight_grads:
                torch.bmm(outs[layer].transpose(1, 2), g)
            if layer > 0 or input_grad_first:
                g = torch.bmm(g, ws[layer].transpose(1, 2))

    x_critic = torch.randn(n, b, size.obs + size.act, device=device)
    x_actor = torch.randn(1, b, size.obs, device=device)

    def step(_batch: TensorDict) -> None:
        fwd(w_actor, x_actor)  # next action
        fwd(w_critic, x_critic)  # target reward critics
        fwd(w_critic, x_critic)  # target cost critics
        for _ in range(2):  # online reward and cost critics: forward + backward
            bwd(w_critic, fwd(w_critic, x_critic), weight_grads=True, input_grad_first=False)
        outs_actor = fwd(w_actor, x_actor)  # actor at s
        for _ in range(2):  # both ensembles at the new action, backward to the action only
            bwd(w_critic, fwd(w_critic, x_critic), weight_grads=False, input_grad_first=True)
        bwd(w_actor, outs_actor, weight_grads=True, input_grad_first=False)

    return step


def build(mode: str, size: Size, device: torch.device) -> Callable[[TensorDict], None] | str:
    """The step of ``mode``, or why it is skipped on this device."""
    if mode == "eager":
        return ours(size, device)
    if mode == "compiled":
        return ours(size, device, compile_=True)
    if mode == "cudagraphs":
        if device.type != "cuda":
            return "skipped: CUDA graphs need --device cuda"
        return ours(size, device, cudagraphs=True)
    if mode == "bf16":
        ok, why = bf16_support(device)
        if not ok:
            return f"skipped: no native bf16 ({why})"
        return ours(size, device, precision="bf16")
    if mode == "torchrl_tqc":
        return torchrl_tqc(size, device, False)
    if mode == "torchrl_tqc_compiled":
        return torchrl_tqc(size, device, True)
    if mode == "authors":
        return authors_style_update(size.obs, size.act, size.n, size.m, size.hidden,
                                    device=device, policy_delay=size.policy_delay)
    raise ValueError(f"--modes: unknown mode {mode!r}; choose from {', '.join(MODES)}.")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def run(modes: list[str], size: Size, device: torch.device, repeats: int, iters: int,
        warmup: int) -> tuple[dict[str, float], dict[str, str]]:
    """Median over ``repeats`` interleaved rounds of the mean seconds per update, per mode."""
    batch = make_batch(size, device)
    steps, skipped = {"floor": floor_update(size, device)}, {}
    for mode in modes:
        torch.manual_seed(0)
        made = build(mode, size, device)
        if isinstance(made, str):
            skipped[mode] = made
        else:
            steps[mode] = made
    for step in steps.values():  # compilation and graph capture happen here
        for _ in range(warmup):
            step(batch)
    _sync(device)
    rounds: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(repeats):
        for name, step in steps.items():
            _sync(device)
            start = time.perf_counter()
            for _ in range(iters):
                step(batch)
            _sync(device)
            rounds[name].append((time.perf_counter() - start) / iters)
    return {name: statistics.median(ts) for name, ts in rounds.items()}, skipped


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument("--modes", default="eager,compiled,bf16,torchrl_tqc,"
                        "torchrl_tqc_compiled,authors",
                        help=f"comma list from {','.join(MODES)}")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved rounds")
    parser.add_argument("--iters", type=int, default=10, help="updates per mode per round")
    parser.add_argument("--warmup", type=int, default=5, help="untimed updates per mode")
    parser.add_argument("--size", choices=sorted(SIZES), default="velocity")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--dry-run", action="store_true",
                        help="tiny networks, 1 round of 2 updates: checks that every mode builds")
    parser.add_argument("--malloc", choices=MALLOC_CHOICES, default="retain", help=MALLOC_HELP)
    args = parser.parse_args(argv)
    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODES]
    if bad:
        parser.error(f"--modes: unknown {bad}; choose from {','.join(MODES)}")
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda: CUDA is not available")
    size = SIZES[args.size]
    repeats, iters, warmup = args.repeats, args.iters, args.warmup
    if args.dry_run:
        size = replace(TINY)
        repeats, iters, warmup = 1, 2, 4
    torch.set_num_threads(args.threads)
    malloc = set_malloc(args.malloc)
    name = "tiny (dry run)" if args.dry_run else args.size
    print(f"size {name}: batch {size.batch}, obs {size.obs}, act {size.act}, {size.n}+{size.n} "
          f"critics x {size.m} quantiles (drop {size.drop_r}/{size.drop_c} per net), MLP "
          f"{size.hidden}x{size.hidden}, policy delay {size.policy_delay}; device {device}, "
          f"torch threads {torch.get_num_threads()}; median of {repeats} interleaved rounds "
          f"of {iters} updates after {warmup} warm-up; malloc {malloc}")
    times, skipped = run(modes, size, device, repeats, iters, warmup)
    floor = times["floor"]
    print(f"  {'mode':24s} {'ms/update':>10s} {'updates/s':>10s} {'/ floor':>8s}")
    for mode, t in times.items():
        print(f"  {mode:24s} {t * 1e3:10.2f} {1 / t:10.1f} {t / floor:8.2f}")
    for mode, why in skipped.items():
        print(f"  {mode:24s} {why}")
    ours_modes = [m for m in ("eager", "compiled", "cudagraphs", "bf16") if m in times]
    if ours_modes:
        best = min(ours_modes, key=times.get)
        print(f"  fastest of ours: {best}")
        for ref in ("compiled", "bf16", "cudagraphs"):
            if ref in times and "eager" in times:
                print(f"  eager / {ref:21s} = {times['eager'] / times[ref]:6.2f}")
        for ref in ("torchrl_tqc", "torchrl_tqc_compiled", "authors"):
            if ref in times:
                print(f"  {ref} / ours {best:10s} = {times[ref] / times[best]:6.2f}")
                if best != "eager" and "eager" in times:
                    print(f"  {ref} / ours eager      = {times[ref] / times['eager']:6.2f}")


if __name__ == "__main__":
    main()
