"""Time one full COX-Q update against TorchRL's TQCLoss and the bare matrix-multiply floor.

One update = targets + critic losses + actor + α + λ, backward, four Adam steps and the Polyak
target update, at the reference size (the velocity preset, docs/ALGORITHM.md): 5 reward + 5
cost critics x 25 quantiles, 256x256 MLPs, batch 256, obs 17, act 6. In the same process, for
each thread count:

* ``coxq``: TQCCostLoss (eager, and ``torch.compile``d when ``--compile``);
* ``tqc``: TorchRL's plain TQCLoss with 5 critics (the same update without the cost half);
* ``floor``: the same GEMMs as the coxq update (forward, input and weight gradients, as
  batched matmuls over the ensembles) with no elementwise work, activation or optimiser.

Prints the median time per update and the ratios coxq/tqc and coxq/floor.

    python benchmarks/bench_loss_update.py [--threads 1 2] [--iters 30] [--compile]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.objectives import SoftUpdate, TQCLoss

from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss

OBS, ACT, M, N, B, H = 17, 6, 25, 5, 256, 256


def make_batch() -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            "observation": torch.randn(B, OBS, generator=g),
            "action": torch.rand(B, ACT, generator=g) * 2 - 1,
            "next": {
                "observation": torch.randn(B, OBS, generator=g),
                "reward": torch.randn(B, 1, generator=g),
                "cost": (torch.rand(B, 1, generator=g) < 0.1).float(),
                "done": torch.zeros(B, 1, dtype=torch.bool),
                "terminated": torch.zeros(B, 1, dtype=torch.bool),
            },
        },
        batch_size=[B],
    )


def _optimisers(loss, groups: dict[str, list[str]]) -> list[torch.optim.Optimizer]:
    named = dict(loss.named_parameters())
    opts = []
    for prefix_list in groups.values():
        params = [p for n, p in named.items() if any(n.startswith(pf) for pf in prefix_list)]
        opts.append(torch.optim.Adam(params, lr=3e-4))
    return opts


def coxq_update(compile_: bool) -> Callable[[TensorDict], None]:
    spec = Bounded(-1, 1, (ACT,))
    loss = TQCCostLoss(
        make_tanh_normal_actor(OBS, spec),
        make_quantile_critic(OBS, ACT, M),
        make_quantile_critic(OBS, ACT, M),
        cost_limit=2.5,
        num_qvalue_nets=N,
        num_quantiles=M,
    )
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    groups = loss.param_groups(lr_actor=3e-4, lr_critic=3e-4, lr_alpha=3e-4, lr_lambda=3e-4)
    opts = [torch.optim.Adam(g["params"], lr=g["lr"]) for g in groups]
    return _make_step(loss, opts, updater, compile_)


def tqc_update(compile_: bool) -> Callable[[TensorDict], None]:
    spec = Bounded(-1, 1, (ACT,))
    loss = TQCLoss(make_tanh_normal_actor(OBS, spec), make_quantile_critic(OBS, ACT, M),
                   num_qvalue_nets=N, top_quantiles_to_drop_per_net=2)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    opts = _optimisers(
        loss,
        {"actor": ["actor_network_params"], "critics": ["qvalue_network_params"],
         "alpha": ["log_alpha"]},
    )
    return _make_step(loss, opts, updater, compile_)


def _make_step(loss, opts, updater, compile_: bool) -> Callable[[TensorDict], None]:
    def losses(batch: TensorDict) -> torch.Tensor:
        out = loss(batch)
        return sum(v for k, v in out.items() if k.startswith("loss_"))

    def grads(batch: TensorDict) -> None:
        losses(batch).backward()

    grad_fn = torch.compile(grads, dynamic=False) if compile_ else grads

    def step(batch: TensorDict) -> None:
        grad_fn(batch)
        for opt in opts:
            opt.step()
            opt.zero_grad(set_to_none=True)
        updater.step()

    return step


def floor_update() -> Callable[[TensorDict], None]:
    """The coxq update's GEMMs only: same shapes, same count, nothing else."""
    critic_layers = [(OBS + ACT, H), (H, H), (H, M)]
    actor_layers = [(OBS, H), (H, H), (H, 2 * ACT)]

    def weights(layers, n):
        return [torch.randn(n, i, o) * 0.01 for i, o in layers]

    w_critic = weights(critic_layers, N)
    w_actor = weights(actor_layers, 1)
    acts = {}

    def fwd(ws, n, x):
        outs = [x]
        for w in ws:
            x = torch.bmm(x, w)
            outs.append(x)
        acts[n] = outs
        return outs

    def bwd(ws, outs, weight_grads: bool, input_grad_first: bool):
        g = torch.ones_like(outs[-1])
        for layer in reversed(range(len(ws))):
            if weight_grads:
                torch.bmm(outs[layer].transpose(1, 2), g)
            if layer > 0 or input_grad_first:
                g = torch.bmm(g, ws[layer].transpose(1, 2))

    x_critic = torch.randn(N, B, OBS + ACT)
    x_actor = torch.randn(1, B, OBS)

    def step(_batch: TensorDict) -> None:
        fwd(w_actor, 1, x_actor)  # next action
        fwd(w_critic, N, x_critic)  # target reward critics
        fwd(w_critic, N, x_critic)  # target cost critics
        for _ in range(2):  # online reward and cost critics: forward + backward
            outs = fwd(w_critic, N, x_critic)
            bwd(w_critic, outs, weight_grads=True, input_grad_first=False)
        outs_actor = fwd(w_actor, 1, x_actor)  # actor at s
        for _ in range(2):  # both ensembles at the new action, backward to the action only
            outs = fwd(w_critic, N, x_critic)
            bwd(w_critic, outs, weight_grads=False, input_grad_first=True)
        bwd(w_actor, outs_actor, weight_grads=True, input_grad_first=False)

    return step


def median_time(step: Callable[[TensorDict], None], batch: TensorDict, iters: int, warmup: int):
    for _ in range(warmup):
        step(batch)
    times = []
    for _ in range(iters):
        start = time.perf_counter()
        step(batch)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--iters", type=int, default=30)
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile'd updates")
    args = parser.parse_args()
    batch = make_batch()
    print(f"sizes: batch {B}, obs {OBS}, act {ACT}, {N}+{N} critics x {M} quantiles, "
          f"MLP {H}x{H}; median of {args.iters} updates after {args.warmup} warm-up")
    for threads in args.threads:
        torch.set_num_threads(threads)
        torch.manual_seed(0)
        rows = {
            "floor (GEMMs only)": median_time(floor_update(), batch, args.iters, args.warmup),
            "tqc (TorchRL TQCLoss, eager)": median_time(
                tqc_update(False), batch, args.iters, args.warmup
            ),
            "coxq (TQCCostLoss, eager)": median_time(
                coxq_update(False), batch, args.iters, args.warmup
            ),
        }
        if args.compile:
            rows["tqc (compiled)"] = median_time(tqc_update(True), batch, args.iters, args.warmup)
            rows["coxq (compiled)"] = median_time(
                coxq_update(True), batch, args.iters, args.warmup
            )
        print(f"\ntorch threads: {torch.get_num_threads()}")
        for name, t in rows.items():
            print(f"  {name:32s} {t * 1e3:8.2f} ms/update  ({1 / t:6.1f} updates/s)")
        floor, tqc = rows["floor (GEMMs only)"], rows["tqc (TorchRL TQCLoss, eager)"]
        coxq = rows["coxq (TQCCostLoss, eager)"]
        print(f"  coxq eager / tqc eager    = {coxq / tqc:5.2f}  (bar: <= 2.3)")
        print(f"  coxq eager / floor        = {coxq / floor:5.2f}")
        if args.compile:
            print(f"  coxq compiled / floor     = {rows['coxq (compiled)'] / floor:5.2f}"
                  f"  (bar at 1 thread: <= 3)")
            print(f"  coxq compiled / tqc compiled = "
                  f"{rows['coxq (compiled)'] / rows['tqc (compiled)']:5.2f}")


if __name__ == "__main__":
    main()
