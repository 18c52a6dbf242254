"""Per-step cost of COX exploration against the plain actor, in the same process.

Reference sizes (the velocity preset, docs/ALGORITHM.md): obs 17, act 6, 5 reward + 5 cost
critics x 25 quantiles, 256x256 MLPs. For each batch size (envs per collection step) it times
one policy call under ``ExplorationType.RANDOM`` and ``torch.no_grad()`` (as a collector runs
it): the plain TanhNormal actor, then ``COXExplorationModule`` in modes ``none``,
``optimistic`` and ``cox``. Prints medians and the ratio to the plain actor.

    python benchmarks/bench_exploration.py [--batch 1 16] [--iters 200] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from coxq_torchrl.modules import COXExplorationModule, make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss

OBS, ACT, M, N = 17, 6, 25, 5


def median_ms(fn, td, iters: int) -> float:
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        for _ in range(20):
            fn(td.clone())
        times = []
        for _ in range(iters):
            x = td.clone()
            start = time.perf_counter()
            fn(x)
            times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--iters", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    spec = Bounded(-1, 1, (ACT,))
    actor = make_tanh_normal_actor(OBS, spec)
    loss = TQCCostLoss(actor, make_quantile_critic(OBS, ACT, M), make_quantile_critic(OBS, ACT, M),
                       cost_limit=2.5, num_qvalue_nets=N, num_quantiles=M)
    print(f"torch threads: {torch.get_num_threads()}; obs {OBS}, act {ACT}, {N}+{N} critics x "
          f"{M} quantiles, 256x256 MLPs; median of {args.iters} calls")
    for batch in args.batch:
        shape = [batch] if batch > 1 else []
        td = TensorDict(
            observation=torch.randn(*shape, OBS),
            cox_delta=torch.full((*shape, 1), 2.7),
            batch_size=shape,
        )
        plain = median_ms(actor, td, args.iters)
        print(f"\nbatch {batch}:")
        print(f"  {'plain actor':24s} {plain:7.3f} ms")
        for mode in ("none", "optimistic", "cox"):
            policy = COXExplorationModule(actor, loss, mode=mode, delta=1.0)
            t = median_ms(policy, td, args.iters)
            print(f"  {'COXExploration ' + mode:24s} {t:7.3f} ms  ({t / plain:5.2f}x plain)")


if __name__ == "__main__":
    main()
