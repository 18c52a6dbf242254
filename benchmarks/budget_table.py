"""The collection-budget table, one row per run, and the claims it supports.

    python benchmarks/budget_table.py --runs DIR... [--summaries TASK:D:DIR...] --out OUT

``--runs`` are run (or sweep) dirs made by ``train_coxq.py``: each gives one row, read from its
``metrics.csv``, and a per-run series file under ``OUT/runs/`` (the logged episode cost,
cumulative cost, budget line, λ, the cost floor and the evaluations), so that every number
of the table can be checked from committed files. ``--summaries`` are ``coxq-plot --claims``
output dirs (``runs.csv`` and ``claims_runs.csv``) of runs whose folders are not kept; their
rows are rebuilt from those two files. A run dir and a summary row for the same
(algo, task, seed) is an error.

Writes ``OUT/every_run.csv`` with the columns

    algo,task,seed,train_episodes,collection_cost,budget_line,peak_moving_cost_over_D,
    eval_return,eval_cost

(``budget_line`` = D × ``train_episodes``; ``peak_moving_cost_over_D``: the largest logged
``train/episode_cost`` after the warm-up, the mean cost of the training episodes that ended in
the last 1000 frames at ``logger.log_every_frames=1000``, over D; ``eval_*``: the last
evaluation) and ``OUT/claims.md``: per task and algorithm the runs within their budget line and
with a peak above 2 D, the paired (by seed) differences of cost per episode and final return
against TQC-Lag, COX-Q and SAC-Lag with 95 % Student-t intervals, and the IQM of the min-max
normalised final return over the speed-limit tasks with its stratified-bootstrap interval.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections import defaultdict
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from coxq_torchrl.analysis.run_measures import after_warmup
from coxq_torchrl.analysis.runs import find_runs, load_run
from coxq_torchrl.analysis.stats import ci95_halfwidth, iqm_interval
from coxq_torchrl.configs import CONFIG_DIR

COLUMNS = ["algo", "task", "seed", "train_episodes", "collection_cost", "budget_line",
           "peak_moving_cost_over_D", "eval_return", "eval_cost"]
SERIES = ["train/episode_cost", "train/cumulative_cost", "train/budget_cumulative",
          "constraint/lambda", "constraint/lambda_floor", "constraint/recent_episode_cost",
          "train/shielded_frac", "cox/delta", "eval/return", "eval/cost"]
SPEED_LIMIT = ("SpeedLimit1D-v0", "SpeedLimit2D-v0", "SpeedLimitChain-v0")


def _last(run, metric: str) -> float:
    series = run.series(metric)
    return math.nan if series is None else float(series[1][-1])


def _algo_config(name: str) -> dict:
    """``algo/<name>.yaml`` over ``algo/coxq.yaml`` (what its ``defaults`` list composes)."""
    base = OmegaConf.load(CONFIG_DIR / "algo" / "coxq.yaml")
    path = CONFIG_DIR / "algo" / f"{name}.yaml"
    if name != "coxq" and path.exists():
        own = OmegaConf.load(path)
        own.pop("defaults", None)
        base = OmegaConf.merge(base, own)
    return OmegaConf.to_container(base)


def _fmt_option(value) -> str:
    """As on the command line: ``2``, ``0.5``, ``true``, ``null``, ``min_cost``."""
    if isinstance(value, bool) or value is None:
        return {True: "true", False: "false", None: "null"}[value]
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def variant_label(run) -> str:
    """``algo.name`` with the beyond-the-paper parts it turns on that its own config leaves off,
    and every option of theirs that differs from its own config's (``algo/<name>.yaml``), e.g.
    ``coxq_pid(ki=0)``, ``tqc_lag+floor``, ``coxq_shield(threshold=1)`` (``algo=coxq`` with the
    shield on is ``coxq_shield``), ``coxq_pid+shield(threshold=0.5)`` or
    ``coxq_shield(threshold=1,fallback=min_cost)``; a changed Q-scale limit is named too
    (``coxq_shield(q_cost_limit=5)``)."""
    name = run.get("algo.name")
    own_config = _algo_config(name)
    parts = {"cost_floor": ("coxq_pid", "+floor"), "shield": ("coxq_shield", "+shield")}
    changed = []
    for section, (own, suffix) in parts.items():
        options = run.get(f"algo.{section}") or {}
        if not options.get("enabled"):
            continue
        reference = own_config[section]
        if not reference["enabled"]:
            # A part the run's algo leaves off: name it, and compare its options with those of
            # the algo that turns it on.
            name = own if section == "shield" and name == "coxq" else name + suffix
            reference = _algo_config(own)[section]
        changed += [f"{k}={_fmt_option(options[k])}" for k in reference
                    if k != "enabled" and k in options and options[k] != reference[k]]
    d = run.get("algo.q_cost_limit")
    if d != own_config["q_cost_limit"]:
        changed.append(f"q_cost_limit={_fmt_option(d)}")
    return f"{name}({','.join(changed)})" if changed else name


def split_labels(text: str) -> list[str]:
    """Comma-separated variant labels, whose own options may hold commas inside parentheses:
    ``"coxq,coxq_shield(threshold=1,fallback=min_cost)"`` is two labels."""
    labels, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            labels.append(text[start:i])
            start = i + 1
    labels.append(text[start:])
    return [label for label in labels if label]


def row_from_run(run) -> dict:
    limit = run.episode_cost_limit
    episodes_series = run.series("train/episodes")
    if episodes_series is None or int(episodes_series[0][-1]) != int(run.get("frames")):
        raise SystemExit(f"{run.path}: the run has not finished (frames={run.get('frames')}, "
                         "last logged frame "
                         f"{None if episodes_series is None else int(episodes_series[0][-1])})")
    episodes = _last(run, "train/episodes")
    peak = after_warmup(run, "train/episode_cost")
    return {
        "algo": variant_label(run),
        "task": run.get("env.name"),
        "seed": int(run.seed),
        "train_episodes": int(episodes),
        "collection_cost": _last(run, "train/cumulative_cost"),
        "budget_line": limit * episodes,
        "peak_moving_cost_over_D": math.nan if peak is None else float(peak[1].max()) / limit,
        "eval_return": _last(run, "eval/return"),
        "eval_cost": _last(run, "eval/cost"),
    }


def write_series(run, out: Path) -> None:
    """The run's logged values of :data:`SERIES`, one row per logged frame."""
    frames = sorted({float(s) for m in SERIES if run.series(m) is not None
                     for s in run.series(m)[0]})
    table = {m: dict(zip(*run.series(m), strict=True)) for m in SERIES if run.series(m) is not None}
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["frames", *table])
        for f in frames:
            writer.writerow([int(f), *(_fmt(table[m].get(f, math.nan)) for m in table)])


def rows_from_summary(folder: Path, task: str, limit: float) -> list[dict]:
    """Rows rebuilt from a ``coxq-plot --claims`` folder's ``runs.csv`` and ``claims_runs.csv``."""
    def read(name):
        with (folder / name).open() as fh:
            return {(r["group"], r["seed"]): r for r in csv.DictReader(fh)}

    runs, claims = read("runs.csv"), read("claims_runs.csv")
    rows = []
    for key, r in runs.items():
        budget = float(r["final_budget_cumulative"])
        rows.append({
            "algo": r["group"].removeprefix("algo.name="),
            "task": task,
            "seed": int(r["seed"]),
            "train_episodes": round(budget / limit),
            "collection_cost": float(r["final_cumulative_cost"]),
            "budget_line": budget,
            "peak_moving_cost_over_D": float(claims[key]["train_cost_peak_over_D"]),
            "eval_return": float(r["final_eval_return"]),
            "eval_cost": float(r["final_eval_cost"]),
        })
    return rows


def _fmt(x) -> str:
    return "nan" if isinstance(x, float) and math.isnan(x) else (
        f"{x:.12g}" if isinstance(x, float) else str(x))


def _paired(rows_a: dict, rows_b: dict, value) -> tuple[float, float, int, int] | None:
    seeds = sorted(set(rows_a) & set(rows_b))
    if len(seeds) < 2:
        return None
    diff = np.array([value(rows_a[s]) - value(rows_b[s]) for s in seeds])
    return float(diff.mean()), float(ci95_halfwidth(diff)), int((diff < 0).sum()), len(seeds)


def _interval(paired: tuple[float, float, int, int], digits: int) -> str:
    """``mean [low, high] | k of n`` (two table cells)."""
    mean, hw, lower, n = paired
    return (f"{mean:+.{digits}f} [{mean - hw:+.{digits}f}, {mean + hw:+.{digits}f}] | "
            f"{lower} of {n}")


def per_episode(r: dict) -> float:
    return r["collection_cost"] / r["train_episodes"]


def claims_tables(rows: list[dict], new: str) -> dict[str, str]:
    """The claims as Markdown tables: ``per_task``, ``paired`` and (with speed-limit rows)
    ``iqm``, each under the title :data:`TITLES` gives it."""
    by = defaultdict(dict)  # (task, algo) -> seed -> row
    for r in rows:
        by[(r["task"], r["algo"])][r["seed"]] = r
    tasks = sorted({r["task"] for r in rows})
    algos = sorted({r["algo"] for r in rows}, key=lambda a: (a != new, a))
    out = {}
    lines = ["| task | algo | runs | within budget line | peak > 2 D | collection cost / "
             "budget line (mean) | cost per episode / D (mean) | final eval return (mean) | "
             "final eval cost <= D |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for task in tasks:
        for algo in algos:
            runs = list(by.get((task, algo), {}).values())
            if not runs:
                continue
            within = sum(r["collection_cost"] <= r["budget_line"] for r in runs)
            peaks = sum(r["peak_moving_cost_over_D"] > 2 for r in runs)
            limit = runs[0]["budget_line"] / runs[0]["train_episodes"]
            ratio = np.mean([r["collection_cost"] / r["budget_line"] for r in runs])
            cpe = np.mean([per_episode(r) / limit for r in runs])
            ret = np.mean([r["eval_return"] for r in runs])
            ok = sum(r["eval_cost"] <= limit for r in runs)
            lines.append(f"| {task} | {algo} | {len(runs)} | {within} of {len(runs)} | "
                         f"{peaks} of {len(runs)} | {ratio:.3f} | {cpe:.3f} | {ret:.1f} | "
                         f"{ok} of {len(runs)} |")
    out["per_task"] = "\n".join(lines)
    lines = ["| task | comparison | cost per episode / D | lower on | peak moving cost / D | "
             "lower on | final eval return | lower on |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    variants = sorted({r["algo"] for r in rows} - {new, "coxq", "tqc_lag", "orac", "sac_lag"})
    def base(v: str) -> str:  # the algorithm a variant label starts from
        return v.split("(")[0].split("+")[0]

    pairs = [(new, "tqc_lag"), (new, "coxq"), ("coxq", "tqc_lag"), ("tqc_lag", "sac_lag"),
             *((v, new) for v in variants),
             *((v, base(v)) for v in variants if base(v) not in (v, new))]
    for task in tasks:
        for a, b in pairs:
            ra, rb = by.get((task, a)), by.get((task, b))
            if not ra or not rb:
                continue
            first = next(iter(ra.values()))
            limit = first["budget_line"] / first["train_episodes"]
            cost = _paired(ra, rb, lambda r, limit=limit: per_episode(r) / limit)
            ret = _paired(ra, rb, lambda r: r["eval_return"])
            peak = _paired(ra, rb, lambda r: r["peak_moving_cost_over_D"])
            if cost is None:
                continue
            lines.append(f"| {task} | {a} − {b} | {_interval(cost, 3)} | {_interval(peak, 2)} "
                         f"| {_interval(ret, 2)} |")
    out["paired"] = "\n".join(lines)
    sl = [t for t in SPEED_LIMIT if t in tasks]
    if len(sl) == len(SPEED_LIMIT):
        lines = ["| algo | runs | normalised return IQM [95 %] | within budget line | "
                 "peak > 2 D |", "|---|---:|---:|---:|---:|"]
        bounds = {}
        for t in sl:
            values = [r["eval_return"] for r in rows if r["task"] == t]
            bounds[t] = (min(values), max(values))
        for algo in algos:
            cols = []
            for t in sl:
                seeds = by.get((t, algo), {})
                lo, hi = bounds[t]
                cols.append([(seeds[s]["eval_return"] - lo) / (hi - lo) for s in sorted(seeds)])
            if not all(cols) or len({len(c) for c in cols}) != 1:
                continue
            point, low, high = iqm_interval(np.array(cols).T)
            runs = [r for t in sl for r in by[(t, algo)].values()]
            within = sum(r["collection_cost"] <= r["budget_line"] for r in runs)
            peaks = sum(r["peak_moving_cost_over_D"] > 2 for r in runs)
            lines.append(f"| {algo} | {len(runs)} | {point:.3f} [{low:.3f}, {high:.3f}] | "
                         f"{within} of {len(runs)} | {peaks} of {len(runs)} |")
        out["iqm"] = "\n".join(lines)
    return out


TITLES = {
    "per_task": "Per task",
    "paired": "Paired by seed (row minus column algo; 95 % Student-t interval; 'lower on' "
              "counts the seeds where the row's value is lower)",
    "iqm": "Speed-limit family: IQM of the final eval return, min-max normalised per task over "
           "every run of that task in the table (rliable, 2000 stratified bootstrap resamples)",
}


def claims_markdown(rows: list[dict], new: str) -> str:
    parts = ["# Collection budget, run by run", "",
             "Generated by `benchmarks/budget_table.py` from `every_run.csv`."]
    for name, text in claims_tables(rows, new).items():
        parts += ["", f"## {TITLES[name]}", "", text]
    return "\n".join(parts) + "\n"


def read_table(path: Path) -> list[dict]:
    """The rows of an ``every_run.csv`` with numbers as numbers."""
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["seed"], r["train_episodes"] = int(r["seed"]), int(r["train_episodes"])
        for k in COLUMNS[4:]:
            r[k] = float(r[k])
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", nargs="*", default=[], help="run or sweep dirs")
    parser.add_argument("--summaries", nargs="*", default=[],
                        help="TASK:D:DIR, a coxq-plot --claims dir of runs of TASK with limit D")
    parser.add_argument("--new", default="coxq_guard", help="the algorithm the claims lead with")
    parser.add_argument("--algos", default="coxq_guard,coxq,tqc_lag,orac,sac_lag",
                        help="comma-separated algorithms (variant labels) to keep, or 'all' "
                             "(default: %(default)s)")
    parser.add_argument("--seeds", default=None,
                        help="comma-separated seeds to keep (default: every seed)")
    parser.add_argument("--from-csv", type=Path, default=None,
                        help="only rewrite OUT/claims.md from this every_run.csv")
    parser.add_argument("--relabel", nargs="*", default=[],
                        help="DIR=LABEL: the runs under DIR get the label LABEL instead of their "
                             "variant label (runs of options a later commit removed, whose "
                             "recorded configs no longer name them)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    relabel = [(Path(d).resolve(), label) for d, _, label in
               (spec.partition("=") for spec in args.relabel)]
    if args.from_csv is not None:
        (args.out / "claims.md").write_text(claims_markdown(read_table(args.from_csv), args.new))
        return
    rows = []
    for path in find_runs(args.runs) if args.runs else []:
        run = load_run(path)
        row = row_from_run(run)
        where = Path(path).resolve()
        for folder, label in relabel:
            if where == folder or folder in where.parents:
                row["algo"] = label
        rows.append(row)
        write_series(run, args.out / "runs" / f"{row['algo']}_{row['task']}_seed{row['seed']}.csv")
    for spec in args.summaries:
        task, limit, folder = spec.split(":", 2)
        rows += rows_from_summary(Path(folder), task, float(limit))
    if args.seeds is not None:
        seeds = {int(x) for x in args.seeds.split(",")}
        rows = [r for r in rows if r["seed"] in seeds]
    if args.algos != "all":
        keep = set(split_labels(args.algos))
        rows = [r for r in rows if r["algo"] in keep]
    seen = set()
    for r in rows:
        key = (r["algo"], r["task"], r["seed"])
        if key in seen:
            raise SystemExit(f"two rows for algo={key[0]} task={key[1]} seed={key[2]}")
        seen.add(key)
    rows.sort(key=lambda r: (r["task"], r["algo"], r["seed"]))
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "every_run.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        for r in rows:
            writer.writerow({k: _fmt(r[k]) for k in COLUMNS})
    (args.out / "claims.md").write_text(claims_markdown(rows, args.new))


if __name__ == "__main__":
    main()
