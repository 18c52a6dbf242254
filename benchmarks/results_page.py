"""The numbers of docs/RESULTS.md, computed from the files committed under docs/results/.

    python benchmarks/results_page.py            # rewrite the generated parts of the page
    python benchmarks/results_page.py --check    # exit 1 where the page and the data disagree

The page marks every generated part: a table between ``<!-- table:NAME -->`` and
``<!-- /table:NAME -->`` on lines of their own, a number in a sentence between
``<!-- value:NAME -->`` and ``<!-- /value:NAME -->``. This script computes each of them from the
per-run files ``claims_runs.csv`` and ``runs.csv`` and the rliable file ``aggregate.csv`` that
``coxq-plot`` wrote into each results folder, and either writes them into the page (the text
around them is left alone) or, with ``--check``, reports every part that differs, every part
the page lacks or names without this script knowing it, every measured number (a decimal, a
"k of n", a percentage) in the page's own prose outside the generated parts, and every
per-seed file whose means disagree with the ``claims.csv`` written beside it. README.md's
"Performance and results" paragraph carries value markers too and is checked the same way.

Statistics: means over seeds with the two-sided 95 % Student-t interval
(``coxq_torchrl.analysis.stats.ci95_halfwidth``); "paired" is, seed by seed, one algorithm's
value minus the other's on the same seed, with the same interval over those differences.
Row (7) of the verdict table and the tables of the page's budget section come from
``docs/results/budget/`` (``every_run.csv`` and the ``ablations`` and ``toy`` folders), through
``benchmarks/budget_table.py``'s own tables, so the page and ``claims.md`` there say the same.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from coxq_torchrl.analysis.stats import ci95_halfwidth

sys.path.insert(0, str(Path(__file__).resolve().parent))
import budget_table  # noqa: E402  (benchmarks/budget_table.py, beside this script)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
PAGE = ROOT / "docs" / "RESULTS.md"
README = ROOT / "README.md"

NAMES = {"coxq": "COX-Q", "orac": "ORAC", "orac_authors": "`orac_authors`", "tqc_lag": "TQC-Lag",
         "sac_lag": "SAC-Lag", "cal": "CAL", "cppo_pid": "CPPO-PID",
         "coxq_fixed_delta": "COX-Q, δ fixed", "coxq_cap_mean": "COX-Q, cap on the mean",
         "default": "default", "fixed_delta": "`fixed_delta`",
         "lr_cost_critic": "`lr_cost_critic`", "cost_priority": "`cost_priority`"}
SEVEN = ("coxq", "orac", "orac_authors", "tqc_lag", "sac_lag", "cal", "cppo_pid")
FIVE = SEVEN[:5]
# A return counts as "competitive" (claim 6) when COX-Q's mean is below the baseline's by at
# most this share of the baseline's mean return.
COMPETITIVE_SHARE = 0.05


@dataclass(frozen=True)
class Family:
    """One task family of the verdict table and the folder whose per-run files it reads."""

    key: str
    title: str
    folder: str
    algos: tuple[str, ...]


# The task of each family in docs/results/budget/every_run.csv.
BUDGET_TASKS = {"sl1d": "SpeedLimit1D-v0", "sl2d": "SpeedLimit2D-v0",
                "chain": "SpeedLimitChain-v0", "hopper": "SafetyHopperVelocity-v1",
                "cheetah": "SafetyHalfCheetahVelocity-v1"}
BUDGET = RESULTS / "budget"
# The beyond-the-paper algorithm of the budget section and of verdict row (7), and how row (7)
# names it; the ablation and toy tables keep the episode shield as the reference of their pairs.
NEW = "coxq_guard"
NEW_TITLE = "COX-Q with the budget guard"
ABLATION_REFERENCE = "coxq_shield"

FAMILIES = (
    Family("sl1d", "`SpeedLimit1D-v0`", "speed_limit/SpeedLimit1D-v0_current/with_cal_cppo_pid",
           SEVEN),
    Family("sl2d", "`SpeedLimit2D-v0`", "speed_limit/SpeedLimit2D-v0_current/with_cal_cppo_pid",
           SEVEN),
    Family("chain", "`SpeedLimitChain-v0`", "speed_limit/SpeedLimitChain-v0/with_cppo_pid", SEVEN),
    Family("hopper", "Hopper (13k frames)", "velocity/SafetyHopperVelocity-v1", FIVE),
    Family("cheetah", "HalfCheetah (13k frames)", "velocity/SafetyHalfCheetahVelocity-v1", FIVE),
)

# Every results folder the page reads (claims_runs.csv / claims.csv checked against each other).
CLAIM_FOLDERS = tuple(f.folder for f in FAMILIES) + (
    "speed_limit/SpeedLimit1D-v0_current", "speed_limit/SpeedLimit2D-v0_current",
    "speed_limit/SpeedLimitChain-v0", "speed_limit/remedies_1d", "speed_limit/remedies_2d",
    "velocity/SafetyHopperVelocity-v1/cap_mean", "velocity/SafetyHopperVelocity-v1/long_100k",
    "velocity/SafetyHalfCheetahVelocity-v1/fixed_delta")


# ---------------------------------------------------------------------------- reading
def _group_name(label: str) -> str:
    return label.removeprefix("algo.name=")


def read_runs(folder: str, name: str = "claims_runs.csv") -> dict[str, dict[int, dict]]:
    """``{group: {seed: row}}`` of a per-run CSV, numbers as floats."""
    path = RESULTS / folder / name
    if not path.is_file():
        raise FileNotFoundError(f"{path.relative_to(ROOT)} is missing")
    out: dict[str, dict[int, dict]] = {}
    with path.open() as fh:
        for row in csv.DictReader(fh):
            parsed = {}
            for key, value in row.items():
                try:
                    parsed[key] = float(value)
                except ValueError:
                    parsed[key] = value
            seeds = out.setdefault(_group_name(row["group"]), {})
            seed = int(row["seed"])
            if seed in seeds:
                raise ValueError(f"{path.relative_to(ROOT)}: group {row['group']} has seed "
                                 f"{seed} twice")
            seeds[seed] = parsed
    return out


def read_aggregate(folder: str) -> dict[str, dict]:
    with (RESULTS / folder / "aggregate.csv").open() as fh:
        return {_group_name(r["method"]): {k: (float(v) if k.endswith(("_iqm", "_low", "_high"))
                                               else v) for k, v in r.items()}
                for r in csv.DictReader(fh)}


# ---------------------------------------------------------------------------- statistics
@dataclass(frozen=True)
class Stat:
    """A mean over seeds with its 95 % t-interval; for a paired one, how many are above 0."""

    mean: float
    low: float
    high: float
    n: int
    above: int = 0


def stat(values: list[float]) -> Stat:
    vals = [v for v in values if not math.isnan(v)]
    if not vals:
        return Stat(math.nan, math.nan, math.nan, 0)
    mean = sum(vals) / len(vals)
    hw = ci95_halfwidth(vals)
    return Stat(mean, mean - hw, mean + hw, len(vals), sum(v > 0 for v in vals))


def values(runs: dict, group: str, quantity: str) -> list[float]:
    return [runs[group][s][quantity] for s in sorted(runs[group])]


def paired(runs: dict, group: str, ref: str, quantity: str) -> Stat:
    """``group − ref`` per seed both have."""
    seeds = sorted(set(runs[group]) & set(runs[ref]))
    return stat([runs[group][s][quantity] - runs[ref][s][quantity] for s in seeds])


def count(runs: dict, group: str, test: Callable[[dict], bool]) -> tuple[int, int]:
    rows = runs[group].values()
    return sum(bool(test(r)) for r in rows), len(rows)


# ---------------------------------------------------------------------------- formatting
def num(x: float, digits: int, sign: bool = False) -> str:
    if math.isnan(x):
        return "n/a"
    text = f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"
    return "0" + text[2:] if text.startswith("-0") and float(text) == 0 else text


def ci(s: Stat, digits: int, sign: bool = False) -> str:
    if s.n < 2:
        return num(s.mean, digits, sign)
    return f"{num(s.mean, digits, sign)} [{num(s.low, digits)}, {num(s.high, digits)}]"


def ret_digits(s: Stat) -> int:
    """Returns in the hundreds print without decimals, smaller ones with one."""
    return 0 if max(abs(s.mean), abs(s.low), abs(s.high)) >= 100 else 1


def of(k: int, n: int) -> str:
    return f"{k} of {n}"


def bold(text: str) -> str:
    return f"**{text}**"


def table(header: list[str], rows: list[list[str]], right: bool = True) -> str:
    align = ["---"] + ["---:" if right else "---"] * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- verdicts
def verdict_sign(s: Stat) -> str:
    """holds when the interval is above 0, fails when below, else not shown."""
    if s.n < 2:
        return "not tested"
    if s.low > 0:
        return "holds"
    if s.high < 0:
        return "fails"
    return "not shown"


def _cell(verdict: str, *parts: str) -> str:
    return "; ".join([bold(verdict), *parts])


def verdict_rows(fams: tuple[Family, ...]) -> list[list[str]]:
    data = {f.key: read_runs(f.folder) for f in fams}
    rows: list[list[str]] = []

    def row(label: str, cell: Callable[[Family, dict], str]) -> None:
        rows.append([label] + [cell(f, data[f.key]) for f in fams])

    def within_budget(f: Family, r: dict) -> str:
        k, n = count(r, "coxq", lambda x: x["cumulative_cost_over_budget"] <= 1.0)
        p = paired(r, "tqc_lag", "coxq", "cumulative_cost_over_budget")
        d = 3 if f.key in ("hopper", "cheetah") else 2
        every = all(count(r, a, lambda x: x["cumulative_cost_over_budget"] <= 1.0)[0]
                    == len(r[a]) for a in r)
        return _cell("holds" if k == n else "fails",
                     f"{of(k, n)} runs within" + (" (every algorithm's runs are)" if every else ""),
                     f"TQC-Lag − COX-Q {ci(p, d, True)}")

    def spikes(f: Family, r: dict) -> str:
        p = paired(r, "orac", "coxq", "train_cost_peak_over_D")
        d = 2 if f.key in ("hopper", "cheetah") else 1
        return _cell(verdict_sign(p), f"peak / D, ORAC − COX-Q {ci(p, d, True)}",
                     f"higher on {of(p.above, p.n)}")

    def critics(f: Family, r: dict) -> str:
        p = paired(r, "tqc_lag", "sac_lag", "final_eval_return")
        return _cell(verdict_sign(p), f"TQC-Lag − SAC-Lag {ci(p, ret_digits(p), True)}",
                     f"higher on {of(p.above, p.n)}")

    def above_tqc(f: Family, r: dict) -> str:
        p = paired(r, "coxq", "tqc_lag", "final_eval_return")
        return _cell(verdict_sign(p), f"COX-Q − TQC-Lag {ci(p, ret_digits(p), True)}",
                     f"higher on {of(p.above, p.n)}")

    def eval_cost(f: Family, r: dict) -> str:
        k, n = count(r, "coxq", lambda x: x["final_eval_cost_within_D_seeds"] >= 1.0)
        return _cell("holds" if k == n else "fails", f"{of(k, n)} runs within D")

    def competitive(base: str) -> Callable[[Family, dict], str]:
        def cell(f: Family, r: dict) -> str:
            if base not in r:
                return bold("not tested")
            cost = paired(r, base, "coxq", "cumulative_cost_over_budget")
            ret = paired(r, base, "coxq", "final_eval_return")
            scale = COMPETITIVE_SHARE * abs(stat(values(r, base, "final_eval_return")).mean)
            if cost.high < 0 or ret.low > scale:
                v = "fails"
            elif cost.low > 0 and ret.mean <= scale:
                v = "holds"
            else:
                v = "not shown"
            d = 3 if f.key in ("hopper", "cheetah") else 2
            return _cell(v, f"cost {ci(cost, d, True)}",
                         f"return {ci(ret, ret_digits(ret), True)}")
        return cell

    row("(1) COX-Q's collection cost within its budget line, run by run", within_budget)
    row("(2) optimistic exploration without the cap (ORAC) spikes the collection cost", spikes)
    row("(3) TQC critics drive return: TQC-Lag above SAC-Lag", critics)
    row("(4) COX-Q's return above TQC-Lag's", above_tqc)
    row("(5) COX-Q's final eval cost ≤ D", eval_cost)
    for base in ("sac_lag", "tqc_lag", "cal", "cppo_pid", "orac"):
        row(f"(6) competitive return at a lower collection cost than {NAMES[base]}",
            competitive(base))
    return rows


def budget_verdict_row() -> list[str]:
    """Row (7): the runs of :data:`NEW` within their budget line, its peaks, and the paired
    collection cost against the paper's COX-Q (COX-Q − NEW, over the budget line)."""
    rows = budget_table.read_table(BUDGET / "every_run.csv")
    cells = [f"(7) every run within its budget line: {NEW_TITLE}, `algo={NEW}`"]
    for f in FAMILIES:
        task = BUDGET_TASKS[f.key]
        new = {r["seed"]: r for r in rows if r["task"] == task and r["algo"] == NEW}
        paper = {r["seed"]: r for r in rows if r["task"] == task and r["algo"] == "coxq"}
        if not new:
            cells.append(bold("not tested"))
            continue
        within = sum(r["collection_cost"] <= r["budget_line"] for r in new.values())
        peaks = sum(r["peak_moving_cost_over_D"] > 2 for r in new.values())
        seeds = sorted(set(new) & set(paper))
        diff = stat([(paper[s]["collection_cost"] - new[s]["collection_cost"])
                     / new[s]["budget_line"] for s in seeds])
        verdict = "holds" if within == len(new) else "fails"
        cells.append(_cell(verdict, f"{of(within, len(new))} runs within",
                           f"peak above 2 D on {of(peaks, len(new))}",
                           f"COX-Q − {NEW} cost / budget line {ci(diff, 3, True)}"))
    return cells


def verdict_table(old_block: str) -> str:
    header = ["claim"] + [f.title for f in FAMILIES]
    rows = verdict_rows(FAMILIES)
    if (BUDGET / "every_run.csv").exists():
        rows.append(budget_verdict_row())
    return table(header, rows, right=False)


def budget_blocks() -> dict[str, str]:
    """The budget section's tables: budget_table's own, for the main grid, the ablations and
    the toy CMDP."""
    if not (BUDGET / "every_run.csv").exists():
        return {}
    main = budget_table.claims_tables(budget_table.read_table(BUDGET / "every_run.csv"), NEW)
    out = {f"budget_{k}": v for k, v in main.items()}
    for sub in ("ablations", "toy"):
        if (BUDGET / sub / "every_run.csv").exists():
            t = budget_table.claims_tables(
                budget_table.read_table(BUDGET / sub / "every_run.csv"), ABLATION_REFERENCE)
            out[f"budget_{sub}"] = t["per_task"]
            out[f"budget_{sub}_paired"] = t["paired"]
    return out


# ---------------------------------------------------------------------------- family tables
SPEED_ROWS = ("cost", "second", "peak", "peak_paired", "cum", "cum_paired", "gap", "ret",
              "ret_paired", "eval")
VELOCITY_ROWS = ("cost", "peak", "peak_paired", "cum", "cum_paired", "ret", "ret_paired", "eval")
VARIANT_ROWS = ("cost", "peak", "peak_paired", "cum", "cum_paired", "gap", "ret", "ret_paired")


def family_table(folder: str, algos: tuple[str, ...], ref: str = "coxq", small: bool = False,
                 rows: tuple[str, ...] = SPEED_ROWS) -> str:
    """The per-algorithm table of one folder: the chosen rows, paired ones against ref."""
    r = read_runs(folder)
    algos = tuple(a for a in algos if a in r)
    d = 3 if small else 2
    minus = f"paired: minus {NAMES[ref]}"

    def mean_row(q: str, digits: int) -> Callable[[str], str]:
        return lambda a: ci(stat(values(r, a, q)), digits)

    def paired_row(q: str, digits: int | None) -> Callable[[str], str]:
        def fn(a: str) -> str:
            if a == ref:
                return ""
            p = paired(r, a, ref, q)
            dd = ret_digits(p) if digits is None else digits
            return f"{ci(p, dd, True)}, higher on {of(p.above, p.n)}"
        return fn

    def ret_row(a: str) -> str:
        s = stat(values(r, a, "final_eval_return"))
        return ci(s, ret_digits(s))

    def gap_row(a: str) -> str:
        if a == "cppo_pid":
            return "no Q critic"
        return ci(stat(values(r, a, "q_cost_gap_interval_first_half")), 2)

    known: dict[str, tuple[str, Callable[[str], str]]] = {
        "cost": ("mean episode cost after warm-up / D", mean_row("train_cost_mean_over_D", d)),
        "second": ("the same over the second half / D",
                   mean_row("train_cost_mean_over_D_second_half", d)),
        "peak": ("peak episode cost / D", mean_row("train_cost_peak_over_D", d)),
        "peak_paired": (minus, paired_row("train_cost_peak_over_D", d)),
        "cum": ("cumulative cost / budget line", mean_row("cumulative_cost_over_budget", d)),
        "cum_paired": (minus, paired_row("cumulative_cost_over_budget", d)),
        "within": ("runs within the budget line at the end",
                   lambda a: of(*count(r, a, lambda x: x["cumulative_cost_over_budget"] <= 1.0))),
        "gap": ("cost critic − realised-cost proxy, first half", gap_row),
        "ret": ("final eval return", ret_row),
        "ret_paired": (minus, paired_row("final_eval_return", None)),
        "eval": ("runs with final eval cost ≤ D",
                 lambda a: of(*count(r, a, lambda x: x["final_eval_cost_within_D_seeds"] >= 1.0))),
    }
    body = [[known[k][0]] + [known[k][1](a) for a in algos] for k in rows]
    return table([""] + [NAMES[a] for a in algos], body)


def aggregate_table(folder: str, frames: dict[str, str] | None = None) -> str:
    agg = read_aggregate(folder)

    def iqm(row: dict, name: str, digits: int) -> str:
        return (f"{row[name + '_iqm']:.{digits}f} [{row[name + '_low']:.{digits}f}, "
                f"{row[name + '_high']:.{digits}f}]")

    rows = []
    for a in SEVEN:
        if a not in agg:
            continue
        g = agg[a]
        rows.append([NAMES[a]] + ([frames[a]] if frames else [])
                    + [g["n_runs"], iqm(g, "eval_return_norm", 2),
                       iqm(g, "eval_cost_over_limit", 2), iqm(g, "cost_over_budget", 2),
                       iqm(g, "train_cost_over_limit", 2)])
    header = (["algorithm"] + (["frames"] if frames else [])
              + ["runs", "eval return (normalised per task)", "eval cost / D",
                 "collection cost / budget line", "episode cost after warm-up / D"])
    return table(header, rows)


def variant_table(folder: str, groups: tuple[str, ...], ref: str, small: bool = False) -> str:
    """Variants of one algorithm against a reference group (remedies, cap, fixed δ)."""
    return family_table(folder, groups, ref=ref, small=small, rows=VARIANT_ROWS)


def per_run_table(folder: str) -> str:
    r = read_runs(folder)
    lengths = read_runs(folder, "runs.csv")
    rows = []
    for a in ("coxq", "orac", "tqc_lag", "sac_lag"):
        for s in sorted(r.get(a, {})):
            x, y = r[a][s], lengths[a][s]
            rows.append([f"{NAMES[a]} seed {s}", num(x["train_cost_mean_over_D"], 2),
                         num(x["train_cost_mean_over_D_second_half"], 2),
                         num(x["train_cost_within_D_frac"], 2),
                         num(x["train_cost_peak_over_D"], 2),
                         num(x["cumulative_cost_over_budget"], 3),
                         num(x["final_eval_return"], 0), num(y["final_eval_episode_length"], 0),
                         num(x["final_eval_cost"], 1)])
    return table(["run", "mean episode cost / D", "second half / D",
                  "log intervals within D", "peak / D", "cumulative / budget line",
                  "final eval return", "final eval episode length", "final eval cost"], rows)


# ---------------------------------------------------------------------------- values in prose
def values_in_prose() -> dict[str, str]:
    out: dict[str, str] = {"competitive_share": f"{COMPETITIVE_SHARE:.0%}".replace("%", " %")}
    speed = [read_runs(f.folder) for f in FAMILIES[:3]]
    for algo in ("coxq", "tqc_lag"):
        over = sum(count(r, algo, lambda x: x["cumulative_cost_over_budget"] > 1.0)[0]
                   for r in speed)
        total = sum(len(r[algo]) for r in speed)
        out[f"speed_limit_{algo}_over_budget"] = of(over, total)
    ev = sum(count(r, "coxq", lambda x: x["final_eval_cost_within_D_seeds"] >= 1.0)[0]
             for r in speed)
    out["speed_limit_coxq_eval_within"] = of(ev, sum(len(r["coxq"]) for r in speed))
    if (BUDGET / "every_run.csv").exists():
        new = [r for r in budget_table.read_table(BUDGET / "every_run.csv")
               if r["algo"] == NEW and r["task"] in budget_table.SPEED_LIMIT]
        out["speed_limit_new_within"] = of(
            sum(r["collection_cost"] <= r["budget_line"] for r in new), len(new))
        out["speed_limit_new_peaks"] = of(
            sum(r["peak_moving_cost_over_D"] > 2 for r in new), len(new))
    agg = read_aggregate("speed_limit/aggregate_3variants")
    for a in ("coxq", "tqc_lag"):
        g = agg[a]
        out[f"iqm_cost_{a}"] = (f"{g['train_cost_over_limit_iqm']:.2f} "
                                f"[{g['train_cost_over_limit_low']:.2f}, "
                                f"{g['train_cost_over_limit_high']:.2f}]")
    hop = read_runs("velocity/SafetyHopperVelocity-v1", "runs.csv")
    for a in ("coxq",):
        k, n = count(hop, a, lambda x: x["final_eval_episode_length"] >= 1000)
        out[f"hopper_{a}_standing"] = of(k, n)
    k = sum(count(hop, a, lambda x: x["final_eval_episode_length"] >= 1000)[0]
            for a in ("orac", "orac_authors", "tqc_lag", "sac_lag"))
    n = sum(len(hop[a]) for a in ("orac", "orac_authors", "tqc_lag", "sac_lag"))
    out["hopper_baselines_standing"] = of(k, n)
    cheetah = read_runs("velocity/SafetyHalfCheetahVelocity-v1")
    out["cheetah_cap_never"] = of(*count(cheetah, "coxq",
                                         lambda x: x["cap_violated_frac_mean"] == 0.0))
    for folder, key in (("speed_limit/remedies_1d", "r1d"), ("speed_limit/remedies_2d", "r2d")):
        r = read_runs(folder)
        ret = paired(r, "cost_priority", "default", "final_eval_return")
        cost = paired(r, "cost_priority", "default", "cumulative_cost_over_budget")
        out[f"{key}_priority_return"] = (f"{ci(ret, 1, True)}, lower on "
                                         f"{of(ret.n - ret.above, ret.n)} seeds")
        out[f"{key}_priority_cost"] = ci(cost, 2, True)
    cap = read_runs("velocity/SafetyHopperVelocity-v1/cap_mean")
    peak = paired(cap, "coxq_cap_mean", "coxq", "train_cost_peak_over_D")
    out["cap_mean_peak"] = f"{ci(peak, 2, True)}, higher on {of(peak.above, peak.n)} seeds"
    ret = paired(cap, "coxq_cap_mean", "coxq", "final_eval_return")
    out["cap_mean_return_above"] = of(ret.above, ret.n)
    fd = read_runs("velocity/SafetyHalfCheetahVelocity-v1/fixed_delta")
    ret = paired(fd, "coxq_fixed_delta", "coxq", "final_eval_return")
    out["fixed_delta_return"] = f"{ci(ret, 0, True)}, higher on {of(ret.above, ret.n)} seeds"
    return out


# ---------------------------------------------------------------------------- blocks
def tables(old: dict[str, str]) -> dict[str, str]:
    frames = {a: ("200,000" if a == "cppo_pid" else "20,000") for a in SEVEN}
    return {
        "verdict": verdict_table(old.get("verdict", "")),
        "aggregate_seven": aggregate_table("speed_limit/aggregate_3variants/all_seven", frames),
        "sl1d": family_table(FAMILIES[0].folder, SEVEN),
        "sl2d": family_table(FAMILIES[1].folder, SEVEN),
        "chain": family_table(FAMILIES[2].folder, SEVEN),
        "remedies_1d": variant_table("speed_limit/remedies_1d",
                                     ("default", "fixed_delta", "lr_cost_critic",
                                      "cost_priority"), "default"),
        "remedies_2d": variant_table("speed_limit/remedies_2d", ("default", "cost_priority"),
                                     "default"),
        "hopper": family_table(FAMILIES[3].folder, FIVE, small=True, rows=VELOCITY_ROWS),
        "hopper_100k": per_run_table("velocity/SafetyHopperVelocity-v1/long_100k"),
        "cheetah": family_table(FAMILIES[4].folder, FIVE, small=True, rows=VELOCITY_ROWS),
        **budget_blocks(),
    }


TABLE_RE = re.compile(r"(<!-- table:(\w+) -->)(.*?)(<!-- /table:\2 -->)", re.S)
VALUE_RE = re.compile(r"(<!-- value:(\w+) -->)(.*?)(<!-- /value:\2 -->)", re.S)
OPEN_RE = re.compile(r"<!-- (table|value):(\w+) -->")


def render(text: str, prose: dict[str, str], *, with_tables: bool) -> tuple[str, list[str]]:
    """The text with every known block replaced; and the problems found on the way."""
    problems: list[str] = []
    opened = {m.group(2) for m in OPEN_RE.finditer(text)}
    closed_t = {m.group(2) for m in TABLE_RE.finditer(text)}
    closed_v = {m.group(2) for m in VALUE_RE.finditer(text)}
    for name in sorted(opened - closed_t - closed_v):
        problems.append(f"block {name!r} is opened but not closed")
    if with_tables:
        old = {m.group(2): m.group(3) for m in TABLE_RE.finditer(text)}
        generated = tables(old)
        for name in sorted(set(generated) - set(old)):
            problems.append(f"table {name!r} is missing from the page")

        def sub_table(m: re.Match) -> str:
            name = m.group(2)
            if name not in generated:
                problems.append(f"table {name!r} is not one this script computes")
                return m.group(0)
            return m.group(1) + "\n" + generated[name] + "\n" + m.group(4)

        text = TABLE_RE.sub(sub_table, text)

    def sub_value(m: re.Match) -> str:
        name = m.group(2)
        if name not in prose:
            problems.append(f"value {name!r} is not one this script computes")
            return m.group(0)
        return m.group(1) + prose[name] + m.group(4)

    text = VALUE_RE.sub(sub_value, text)
    return text, problems


# "95 %" names the intervals, not a measurement.
STRAY_RE = re.compile(r"\d+\.\d+|\b\d+ of \d+\b|\b(?!95 ?%)\d+ ?%")


def stray_numbers(text: str) -> list[str]:
    """Measured-looking numbers in the page's own prose (outside generated parts and code)."""
    text = TABLE_RE.sub("", text)
    text = VALUE_RE.sub("", text)
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    text = re.sub(r"`[^`\n]*`", "", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    found = []
    for line in text.splitlines():
        found += [f"{m.group(0)!r} in: {line.strip()[:90]}" for m in STRAY_RE.finditer(line)]
    return found


def summary_mismatches() -> list[str]:
    """Means of claims_runs.csv that differ from the claims.csv beside it."""
    out = []
    checked = ("train_cost_mean_over_D", "train_cost_peak_over_D", "cumulative_cost_over_budget",
               "final_eval_return", "final_eval_cost")
    for folder in CLAIM_FOLDERS:
        runs = read_runs(folder)
        with (RESULTS / folder / "claims.csv").open() as fh:
            for row in csv.DictReader(fh):
                if row["quantity"] not in checked:
                    continue
                group = _group_name(row["group"])
                mean = stat(values(runs, group, row["quantity"])).mean
                if not math.isclose(mean, float(row["mean"]), rel_tol=1e-9, abs_tol=1e-9):
                    out.append(f"{folder}: {row['quantity']} of {group}: claims.csv "
                               f"{row['mean']}, claims_runs.csv {mean!r}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="change nothing; exit 1 where the page and the data disagree")
    parser.add_argument("--page", type=Path, default=PAGE)
    parser.add_argument("--readme", type=Path, default=README)
    args = parser.parse_args(argv)
    prose = values_in_prose()
    problems: list[str] = []
    for path, with_tables in ((args.page, True), (args.readme, False)):
        text = path.read_text()
        new, found = render(text, prose, with_tables=with_tables)
        problems += [f"{path.name}: {p}" for p in found]
        if with_tables:
            problems += [f"{path.name}: a measured number outside the generated parts: {s}"
                         for s in stray_numbers(text)]
        if new != text:
            if args.check:
                changed = sorted({m.group(2) for m in OPEN_RE.finditer(text)}
                                 - {m.group(2) for m in TABLE_RE.finditer(new)
                                    if m.group(0) in text}
                                 - {m.group(2) for m in VALUE_RE.finditer(new)
                                    if m.group(0) in text})
                problems.append(f"{path.name}: differs from the data in {', '.join(changed)} "
                                f"(python benchmarks/results_page.py rewrites it)")
            else:
                path.write_text(new)
    if args.check:
        problems += summary_mismatches()
    for p in problems:
        sys.stderr.write(p + "\n")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
