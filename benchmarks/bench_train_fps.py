"""Training throughput of the train_coxq loop: frames/s after warm-up, eager vs compiled.

Runs the real Trainer (default algo = COX-Q, paper velocity setting) on a task for
``--warmup`` random frames and then ``--frames`` training frames (UTD 1, batch 256), and reports
the frames/s of the training phase (collection + exploration + one update per frame). All
configurations run in this one process, one after the other.

    python benchmarks/bench_train_fps.py [--env SafetyHopperVelocity-v1] [--frames 300]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from coxq_torchrl.trainers import Trainer

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def measure(env: str, warmup: int, frames: int, threads: int, compile_: bool, extra) -> float:
    overrides = [
        f"env={env}", f"frames={warmup + frames}", f"collector.warmup_frames={warmup}",
        f"threads={threads}", f"optim.compile={str(compile_).lower()}", "eval.every_frames=0",
        "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false",
        f"logger.log_every_frames={warmup}", *extra,
    ]
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("config", overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(cfg, run_dir)
        marks = {}
        original = trainer._update

        def timed_update(n: int) -> None:
            # Start the clock once warm-up ends (and compilation happened on the first update).
            original(n)
            if trainer.updates >= 3 and "start" not in marks:
                marks["start"], marks["frames"] = time.perf_counter(), trainer.frames

        trainer._update = timed_update
        try:
            trainer.run()
        finally:
            trainer.close()
        return (trainer.frames - marks["frames"]) / (time.perf_counter() - marks["start"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyHopperVelocity-v1")
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("overrides", nargs="*", help="extra hydra overrides")
    args = parser.parse_args()
    print(f"{args.env}: {args.warmup} warm-up frames, then {args.frames} training frames "
          f"(UTD 1, batch 256, default algo); overrides {args.overrides}")
    for threads in args.threads:
        for compile_ in ([False] if args.no_compile else [False, True]):
            fps = measure(args.env, args.warmup, args.frames, threads, compile_, args.overrides)
            mode = "compiled" if compile_ else "eager"
            print(f"  threads={threads} {mode:8s} {fps:7.2f} frames/s")


if __name__ == "__main__":
    main()
