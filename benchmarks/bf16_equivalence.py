"""Does ``optim.precision=bf16`` learn what fp32 learns? Seeds x {fp32, bf16} on the toy tasks.

For each task (``toy``: ``preset=toy env=ToyHazard-v0``; ``speed_limit``:
``preset=speed_limit env=SpeedLimit1D-v0``) and each seed it trains once with
``optim.precision=fp32`` and once with ``bf16`` (one run at a time, one thread), then prints
per run the final evaluation return and the collection cost per training episode, and per task
the fp32 mean with its 95 % t-interval and whether the bf16 mean lies inside it. Results are
appended as JSON lines to ``--out`` as they finish, so an interrupted sweep keeps what ran
(``--resume`` skips the runs already there).

    python benchmarks/bf16_equivalence.py [--tasks toy,speed_limit] [--seeds 0,1,2,3,4]
        [--out bf16_equivalence.jsonl] [--resume] [overrides ...]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir
from scipy import stats

from coxq_torchrl.trainers import Trainer

CONFIGS = Path(__file__).resolve().parents[1] / "coxq_torchrl" / "configs"
TASKS = {
    "toy": ["preset=toy", "env=ToyHazard-v0"],
    "speed_limit": ["preset=speed_limit", "env=SpeedLimit1D-v0"],
}
PRECISIONS = ("fp32", "bf16")


def train_once(task: str, seed: int, precision: str, extra: list[str]) -> dict[str, float]:
    overrides = [*TASKS[task], f"seed={seed}", f"optim.precision={precision}", "threads=1",
                 "progress_bar=false", "logger.backend=", "checkpoint.every_frames=0", *extra]
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("config", overrides)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(cfg, run_dir)
        try:
            trainer.run()
        finally:
            trainer.close()
        summary = trainer.summary()
    episodes = max(summary["episodes"], 1)
    return {
        "task": task, "seed": seed, "precision": precision,
        "eval_return": summary["eval_return"], "eval_cost": summary["eval_cost"],
        "collection_cost": summary["cumulative_cost"] / episodes,
        "frames": summary["frames"], "wall_s": time.perf_counter() - start,
    }


def interval(values: list[float]) -> tuple[float, float, float]:
    """Mean and its two-sided 95 % t-interval (``nan`` width for fewer than 2 values)."""
    mean = statistics.fmean(values)
    if len(values) < 2:
        return mean, math.nan, math.nan
    half = stats.t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def report(rows: list[dict]) -> None:
    print(f"{'task':12s} {'prec':5s} {'seed':>4s} {'eval return':>12s} {'coll. cost':>11s} "
          f"{'wall s':>7s}")
    for r in sorted(rows, key=lambda r: (r["task"], r["precision"], r["seed"])):
        print(f"{r['task']:12s} {r['precision']:5s} {r['seed']:4d} {r['eval_return']:12.2f} "
              f"{r['collection_cost']:11.3f} {r['wall_s']:7.1f}")
    for task in TASKS:
        for metric in ("eval_return", "collection_cost"):
            by = {p: [r[metric] for r in rows if r["task"] == task and r["precision"] == p]
                  for p in PRECISIONS}
            if not by["fp32"] or not by["bf16"]:
                continue
            mean, lo, hi = interval(by["fp32"])
            bf_mean, bf_lo, bf_hi = interval(by["bf16"])
            inside = lo <= bf_mean <= hi if not math.isnan(lo) else None
            print(f"{task:12s} {metric:16s} fp32 {mean:8.3f} [{lo:8.3f}, {hi:8.3f}] "
                  f"(n={len(by['fp32'])})  bf16 {bf_mean:8.3f} [{bf_lo:8.3f}, {bf_hi:8.3f}] "
                  f"(n={len(by['bf16'])})  bf16 mean inside fp32 interval: {inside}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default="toy,speed_limit")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--out", default="bf16_equivalence.jsonl")
    parser.add_argument("--resume", action="store_true", help="skip runs already in --out")
    parser.add_argument("--report-only", action="store_true", help="print --out, train nothing")
    parser.add_argument("overrides", nargs="*", help="extra hydra overrides for every run")
    args = parser.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    bad = [t for t in tasks if t not in TASKS]
    if bad:
        parser.error(f"--tasks: unknown {bad}; choose from {','.join(TASKS)}")
    seeds = [int(s) for s in args.seeds.split(",") if s]
    out = Path(args.out)
    rows = [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []
    if not args.report_only:
        if not args.resume:
            rows = []
            out.write_text("")
        done = {(r["task"], r["seed"], r["precision"]) for r in rows}
        # Seed-major, tasks and precisions interleaved: a partial sweep has matched pairs of
        # both tasks.
        for seed in seeds:
            for task in tasks:
                for precision in PRECISIONS:
                    if (task, seed, precision) in done:
                        continue
                    row = train_once(task, seed, precision, args.overrides)
                    rows.append(row)
                    with out.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                    print(json.dumps(row), flush=True)
    report(rows)


if __name__ == "__main__":
    main()
