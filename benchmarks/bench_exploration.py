"""Per-step cost of COX exploration against the plain actor, in the same process.

Reference sizes (the velocity preset, docs/ALGORITHM.md): obs 17, act 6, 5 reward + 5 cost
critics x 25 quantiles, 256x256 MLPs. For each batch size (envs per collection step) it times
one policy call under ``ExplorationType.RANDOM`` and ``torch.no_grad()`` (as a collector runs
it): the plain TanhNormal actor, then ``COXExplorationModule`` in modes ``none``,
``optimistic`` and ``cox``. The candidates are timed in interleaved rounds (each round times
every candidate once, ``--iters`` calls each), so that a change in machine load hits all of
them alike; it prints the median over rounds of the per-call time and the ratio to the plain
actor, with the thread count.

``--device cuda`` runs everything on the GPU (timed with a synchronisation per round);
``--cudagraphs`` (CUDA only) also times the exploration policies wrapped by
:func:`~coxq_torchrl.modules.cudagraph_policy` (``tensordict.nn.CudaGraphModule``).

``--compile`` also times modes ``optimistic`` and ``cox`` with ``compile=True`` (steps 1-5 as
one ``torch.compile``d graph; compiled before the rounds start).

``--baseline REF`` also times modes ``optimistic`` and ``cox`` of the package as it is at git
revision ``REF`` (exported with ``git archive`` and imported under another name), in the same
interleaved rounds: a before/after comparison that one change in machine load hits alike.

    python benchmarks/bench_exploration.py [--batch 1 16] [--iters 200] [--rounds 7]
        [--threads 1] [--device cpu|cuda] [--cudagraphs] [--compile] [--clock wall|cpu]
        [--baseline REF]
"""

from __future__ import annotations

import argparse
import atexit
import importlib
import io
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from coxq_torchrl.modules import COXExplorationModule, cudagraph_policy

OBS, ACT, M, N = 17, 6, 25, 5


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def interleaved_ms(
    candidates: dict[str, Callable[[TensorDictBase], TensorDictBase]],
    td: TensorDictBase,
    iters: int,
    rounds: int,
    device: torch.device,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, float]:
    """Median over ``rounds`` of each candidate's mean per-call time (ms), interleaved."""
    times: dict[str, list[float]] = {name: [] for name in candidates}
    inputs = [td.clone() for _ in range(iters)]
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        for fn in candidates.values():  # warm-up (and the CUDA-graph capture)
            for x in inputs[:20]:
                fn(x.clone())
        _sync(device)
        for _ in range(rounds):
            for name, fn in candidates.items():
                batch = [x.clone() for x in inputs]
                _sync(device)
                start = clock()
                for x in batch:
                    fn(x)
                _sync(device)
                times[name].append((clock() - start) / iters)
    return {name: statistics.median(t) * 1e3 for name, t in times.items()}


def baseline_package(ref: str) -> ModuleType:
    """``coxq_torchrl`` as it is at git revision ``ref``, imported as ``coxq_baseline``.

    The package is exported to a temporary folder (removed at exit) and its absolute imports
    renamed, so both versions live in one process.
    """
    root = Path(__file__).resolve().parents[1]
    archive = subprocess.run(
        ["git", "-C", str(root), "archive", ref, "coxq_torchrl"], check=True, capture_output=True
    ).stdout
    folder = Path(tempfile.mkdtemp(prefix="coxq_baseline_"))
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(folder, filter="data")
    package = folder / "coxq_baseline"
    (folder / "coxq_torchrl").rename(package)
    for source in package.rglob("*.py"):
        source.write_text(source.read_text().replace("coxq_torchrl", "coxq_baseline"))
    sys.path.insert(0, str(folder))
    return importlib.import_module("coxq_baseline")


def build(package: ModuleType, device: torch.device) -> tuple:
    """The reference actor and loss of ``package`` (``coxq_torchrl`` or a baseline), seeded."""
    modules = importlib.import_module(f"{package.__name__}.modules")
    objectives = importlib.import_module(f"{package.__name__}.objectives")
    torch.manual_seed(0)
    spec = Bounded(-1, 1, (ACT,), device=device)
    actor = modules.make_tanh_normal_actor(OBS, spec).to(device)
    critic = lambda: modules.make_quantile_critic(OBS, ACT, M)  # noqa: E731
    loss = objectives.TQCCostLoss(actor, critic(), critic(), q_cost_limit=2.5, num_qvalue_nets=N,
                                  num_quantiles=M).to(device)
    return modules, actor, loss


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16])
    parser.add_argument("--iters", type=int, default=200, help="calls per candidate per round")
    parser.add_argument("--rounds", type=int, default=7, help="interleaved rounds (median)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                        help="wall time, or this thread's CPU time (steadier on a loaded CPU "
                        "machine; not for --device cuda)")
    parser.add_argument("--cudagraphs", action="store_true",
                        help="also time the policies wrapped in CudaGraphModule (CUDA only)")
    parser.add_argument("--compile", action="store_true",
                        help="also time modes optimistic and cox with compile=True")
    parser.add_argument("--baseline", metavar="REF", default=None,
                        help="also time modes optimistic and cox as of git revision REF")
    args = parser.parse_args()
    if args.device == "cuda" and not torch.cuda.is_available():
        parser.error("--device cuda asked for but CUDA is not available")
    if args.cudagraphs and args.device != "cuda":
        parser.error("--cudagraphs needs --device cuda (CUDA graphs replay GPU kernels)")
    if args.clock == "cpu" and (args.device == "cuda" or args.threads != 1):
        parser.error("--clock cpu measures one CPU thread: use it with --device cpu --threads 1")
    clock = time.perf_counter if args.clock == "wall" else time.thread_time
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    baseline = None
    if args.baseline is not None:
        baseline = build(baseline_package(args.baseline), device)
    _, actor, loss = build(sys.modules["coxq_torchrl"], device)
    print(f"device {device}; torch threads: {torch.get_num_threads()}; obs {OBS}, act {ACT}, "
          f"{N}+{N} critics x {M} quantiles, 256x256 MLPs; median of {args.rounds} interleaved "
          f"rounds of {args.iters} calls; {args.clock} clock")
    for batch in args.batch:
        shape = [batch] if batch > 1 else []
        td = TensorDict(
            observation=torch.randn(*shape, OBS),
            cox_delta=torch.full((*shape, 1), 2.7),
            batch_size=shape,
        ).to(device)
        candidates: dict[str, Callable] = {"plain actor": actor}
        if baseline is not None:
            modules, base_actor, base_loss = baseline
            for mode in ("optimistic", "cox"):
                candidates[f"{args.baseline} {mode}"] = modules.COXExplorationModule(
                    base_actor, base_loss, mode=mode, delta=1.0)
        for mode in ("none", "optimistic", "cox"):
            policy = COXExplorationModule(actor, loss, mode=mode, delta=1.0)
            candidates[f"COXExploration {mode}"] = policy
            if args.cudagraphs:
                candidates[f"COXExploration {mode} +graph"] = cudagraph_policy(policy)
            if args.compile and mode != "none":
                candidates[f"COXExploration {mode} compiled"] = COXExplorationModule(
                    actor, loss, mode=mode, delta=1.0, compile=True)
        result = interleaved_ms(candidates, td, args.iters, args.rounds, device, clock)
        plain = result["plain actor"]
        print(f"\nbatch {batch}:")
        for name, t in result.items():
            ratio = "" if name == "plain actor" else f"  ({t / plain:5.2f}x plain)"
            print(f"  {name:32s} {t:7.3f} ms{ratio}")


if __name__ == "__main__":
    main()
