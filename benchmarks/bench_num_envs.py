"""Training throughput with many envs per collection step, at several update-to-data ratios.

Runs the real Trainer (default algo = COX-Q) on a task with ``collector.num_envs`` envs
stepped together and ``collector.frames_per_batch = num_envs`` (one step of every env per
collector batch; the frames per batch must be a multiple of the env count), for
``--warmup`` uniform-random frames and then ``--frames`` training frames, once per UTD
(``optim.utd``: updates per collected transition, 1 being the authors' velocity setting). It
reports, for the training phase only, frames/s and updates/s, in one process, one
configuration after the other.

    python benchmarks/bench_num_envs.py [--env SafetyHopperVelocity-v1] [--num-envs 64]
        [--utd 1 0.25] [--warmup 1024] [--frames 640] [--threads 1] [--device cpu|cuda]
        [--cudagraphs] [overrides ...]

``--cudagraphs`` adds the override ``optim.cudagraphs=true`` (CUDA only). ``--frames`` is
rounded up to whole batches.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from coxq_torchrl.trainers import Trainer
from coxq_torchrl.trainers.signals import Interrupted

CONFIGS = Path(__file__).resolve().parents[1] / "coxq_torchrl" / "configs"


def measure(
    env: str, num_envs: int, utd: float, warmup: int, frames: int, threads: int, device: str,
    extra: list[str],
) -> tuple[float, float, int, int, bool]:
    """``(frames/s, updates/s, frames, updates, stopped)`` of the training phase of one run.

    ``stopped``: a SIGTERM/SIGINT (e.g. ``timeout``) ended the run early; the rates are those
    of the part that ran.
    """
    overrides = [
        f"env={env}", f"frames={warmup + frames}", f"collector.warmup_frames={warmup}",
        f"collector.num_envs={num_envs}", f"collector.frames_per_batch={num_envs}",
        f"optim.utd={utd}", f"threads={threads}", f"device={device}", "eval.every_frames=0",
        "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false",
        f"logger.log_every_frames={warmup + frames}", *extra,
    ]
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("config", overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(cfg, run_dir)
        marks: dict[str, float] = {}
        original = trainer._update

        def timed_update(n: int) -> None:
            # The clock starts after the first batch that trained (warm-up and first-call
            # costs such as a CUDA-graph capture are behind it).
            original(n)
            if trainer.updates > 0 and "start" not in marks:
                marks.update(start=time.perf_counter(), frames=trainer.frames,
                             updates=trainer.updates)

        trainer._update = timed_update
        stopped = False
        try:
            trainer.run()
        except Interrupted:  # the trainer finished its step and stopped on the signal
            stopped = True
        finally:
            trainer.close()
        if "start" not in marks:
            raise RuntimeError(f"no update ran in {warmup + frames} frames (warm-up {warmup})")
        elapsed = time.perf_counter() - marks["start"]
        done_frames = trainer.frames - int(marks["frames"])
        done_updates = trainer.updates - int(marks["updates"])
        return done_frames / elapsed, done_updates / elapsed, done_frames, done_updates, stopped


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyHopperVelocity-v1")
    parser.add_argument("--num-envs", type=int, nargs="+", default=[64])
    parser.add_argument("--utd", type=float, nargs="+", default=[1.0, 0.25])
    parser.add_argument("--warmup", type=int, default=1024, help="uniform-random frames")
    parser.add_argument("--frames", type=int, default=640, help="training frames (measured)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    parser.add_argument("--cudagraphs", action="store_true", help="optim.cudagraphs=true")
    parser.add_argument("overrides", nargs="*", help="extra hydra overrides")
    args = parser.parse_args()
    for name in ("num_envs", "utd"):
        bad = [v for v in getattr(args, name) if v <= 0]
        if bad:
            parser.error(f"--{name.replace('_', '-')} must be > 0, got {bad}")
    if args.cudagraphs and args.device != "cuda":
        parser.error("--cudagraphs needs --device cuda")
    extra = [*args.overrides, *(["optim.cudagraphs=true"] if args.cudagraphs else [])]
    print(f"{args.env}: {args.warmup} warm-up frames, then {args.frames} training frames per "
          f"run; frames_per_batch = num_envs; device {args.device}, threads {args.threads}; "
          f"overrides {extra}")
    for num_envs in args.num_envs:
        # Whole batches: the warm-up and the measured phase are multiples of num_envs.
        warmup = -(-args.warmup // num_envs) * num_envs
        frames = -(-args.frames // num_envs) * num_envs
        for utd in args.utd:
            fps, ups, n_frames, n_updates, stopped = measure(
                args.env, num_envs, utd, warmup, frames, args.threads, args.device, extra
            )
            note = "; stopped by a signal, partial run" if stopped else ""
            print(f"  num_envs={num_envs:3d} utd={utd:<5g} {fps:8.2f} frames/s  "
                  f"{ups:8.2f} updates/s  ({n_frames} frames, {n_updates} updates timed{note})",
                  flush=True)
            if stopped:
                raise SystemExit(143)


if __name__ == "__main__":
    main()
