"""The claims table of coxq-plot (coxq_torchrl.analysis.run_measures, .claims,
.claims_markdown, ``coxq-plot --claims``) on synthetic run dirs, against hand-computed values."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from toy_run import write_run

from coxq_torchrl.analysis import (
    claims_markdown,
    claims_summary_markdown,
    claims_table,
    find_runs,
    group_runs,
    load_run,
    main,
)
from coxq_torchrl.analysis import run_measures as rm
from coxq_torchrl.analysis.cli import rename_groups
from coxq_torchrl.analysis.runs import Run

T975_1 = 12.706204736174707  # t_{0.975, 1}

# D = 2, warm-up 100 frames: the values logged at frame 100 are warm-up and never counted.
COXQ0 = {
    "train/episode_cost": [(100, 50.0), (200, 6.0), (300, 1.0), (400, 1.0), (500, 0.0)],
    "eval/return": [(250, 1.0), (500, 10.0)],
    "eval/cost": [(250, 4.0), (500, 1.0)],
    "train/cumulative_cost": [(250, 12.0), (500, 30.0)],
    "train/budget_cumulative": [(250, 10.0), (500, 20.0)],
    "cox/cap_violated_frac": [(100, 0.9), (200, 0.4), (300, 0.2), (400, 0.0), (500, 0.0)],
    "cox/mgda_active_frac": [(200, 0.2), (300, 0.1), (400, 0.0), (500, 0.1)],
    "cox/delta": [(100, 2.0), (200, 1.0), (300, 0.5), (400, 0.5), (500, 0.5)],
    "constraint/q_cost_cvar": [(200, 0.5), (300, 1.0), (400, 2.0), (500, 3.0)],
    "cox/recent_cost": [(100, 0.0), (200, 3.0), (300, 3.0), (400, 1.0), (500, 1.5)],
    "constraint/cost_limit_q": [(100, 2.5), (200, 2.5), (300, 2.5), (400, 2.5), (500, 2.5)],
}
COXQ1 = {
    "train/episode_cost": [(200, 2.0), (300, 2.0), (400, 8.0), (500, 4.0)],
    "eval/return": [(250, 3.0), (500, 14.0)],
    "eval/cost": [(250, 0.0), (500, 3.0)],
    "train/cumulative_cost": [(500, 10.0)],
    "train/budget_cumulative": [(500, 20.0)],
    "cox/cap_violated_frac": [(200, 0.1), (300, 0.1), (400, 0.1), (500, 0.1)],
    "cox/mgda_active_frac": [(200, 0.0), (300, 0.0), (400, 0.0), (500, 0.0)],
}
TQC = {
    # no COX exploration: the trainer logs the cap and MGDA fractions as 0, which must not count
    0: {"train/episode_cost": [(200, 1.0), (300, 1.0), (400, 1.0), (500, 1.0)],
        "cox/cap_violated_frac": [(200, 0.0), (300, 0.0), (400, 0.0), (500, 0.0)],
        "cox/mgda_active_frac": [(200, 0.0), (300, 0.0), (400, 0.0), (500, 0.0)],
        "eval/return": [(500, 20.0)], "eval/cost": [(500, 2.0)],
        "constraint/q_cost_cvar": [(200, 1.0), (300, 1.0), (400, 2.0), (500, 2.0)],
        "train/cumulative_cost": [(200, 2.0), (300, 4.0), (400, 4.0), (500, 5.0)],
        "train/budget_cumulative": [(500, 20.0)]},
    1: {"train/episode_cost": [(200, 3.0), (300, 3.0), (400, 1.0), (500, 1.0)],
        "eval/return": [(500, 16.0)], "eval/cost": [(500, 5.0)],
        "train/cumulative_cost": [(500, 20.0)], "train/budget_cumulative": [(500, 20.0)]},
    2: {"eval/return": [(500, 100.0)], "eval/cost": [(500, 0.0)],
        "train/cumulative_cost": [(500, 0.0)], "train/budget_cumulative": [(500, 20.0)]},
}


def make_run(run_dir: Path, metrics: dict, *, seed: int, algo: str) -> Path:
    """A run dir as train_coxq.py writes it: .hydra/config.yaml and metrics.csv."""
    mode = {"coxq": "cox", "orac": "optimistic"}.get(algo, "none")
    cfg = {"seed": seed, "frames": 500,
           "env": {"name": "ToyHazard-v0", "episode_cost_limit": 2.0, "gamma": 0.9},
           "algo": {"name": algo, "exploration": {"mode": mode}},
           "collector": {"warmup_frames": 100}}
    return write_run(run_dir, cfg, metrics)


@pytest.fixture
def sweep(tmp_path):
    make_run(tmp_path / "0", COXQ0, seed=0, algo="coxq")
    make_run(tmp_path / "1", COXQ1, seed=1, algo="coxq")
    for i, (seed, metrics) in enumerate(TQC.items()):
        make_run(tmp_path / str(2 + i), metrics, seed=seed, algo="tqc_lag")
    return tmp_path


def _groups(path):
    return group_runs([load_run(p) for p in find_runs(path)], ["algo.name"])


def _rows(groups, **kwargs):
    rows = claims_table(groups, reps=50, **kwargs)
    return {(r["quantity"], r["group"].split("=")[-1]): r for r in rows}


# ---------------------------------------------------------------------------- per-run measures
def test_run_measures_hand_computed(sweep):
    run0, run1 = (load_run(sweep / str(i)) for i in (0, 1))
    # seed 0 after the warm-up: episode costs 6 1 1 0, D = 2
    assert rm.train_cost_over_limit(run0) == 1.0             # mean 2 / D
    assert rm.train_cost_over_limit(run0, "max") == 3.0      # 6 / D (the 50 is warm-up)
    assert rm.train_cost_within_limit_frac(run0) == 0.75     # 1 1 0 of 6 1 1 0
    # halves split at F/2 = 250 (F = 500, the last logged frame): 6 | 1 1 0
    assert rm.train_cost_over_limit(run0, half=1) == 3.0     # 6 / D
    assert rm.train_cost_over_limit(run0, half=2) == pytest.approx(1 / 3)  # (2 / 3) / D
    assert rm.train_cost_over_limit(run1, "max", half=2) == 4.0            # 8 of 2 8 4
    # moving means: window 1: 6 1 1 0; 2: 6 3.5 1 0.5; 3: 6 3.5 8/3 2/3; 4: 6 3.5 8/3 2
    assert [rm.settle_frame(run0, w) for w in (1, 2, 3, 4, 9)] == [300, 400, 500, 500, 500]
    assert math.isnan(rm.settle_frame(run1, 2))               # 2 2 8 4 -> 2 2 5 6 ends > D
    assert rm.settle_frame(load_run(sweep / "2"), 2) == 200   # never above D: the first log
    assert rm.final_value(run0, "eval/return") == 10.0
    assert rm.final_value(run0, "eval/return", last=2) == 5.5
    assert rm.final_value(run0, "eval/return", last=7) == 5.5  # fewer evals than asked: all
    assert rm.cost_over_budget(run0) == 1.5                   # 30 / 20
    assert rm.mean_after_warmup(run0, rm.CAP_VIOLATED) == pytest.approx(0.15)  # 0.4 .2 0 0
    assert rm.cox_mean_after_warmup(run0, rm.CAP_VIOLATED) == pytest.approx(0.15)
    tqc0 = load_run(sweep / "2")                               # mode none, logs zeros
    assert rm.mean_after_warmup(tqc0, rm.CAP_VIOLATED) == 0.0
    assert not rm.has_cox_exploration(tqc0) and rm.has_cox_exploration(run0)
    assert math.isnan(rm.cox_mean_after_warmup(tqc0, rm.MGDA_ACTIVE))
    # q - recent at 200 300 400 500: -2.5 -2 1 1.5; halves split at F/2 = 250
    assert rm.q_cost_gap(run0, 1) == -2.5
    assert rm.q_cost_gap(run0, 2) == pytest.approx(0.5 / 3)
    assert math.isnan(rm.q_cost_gap(run1, 1))                 # seed 1 logs neither
    # the interval proxy, 1 - γ = 0.1: tqc_lag seed 0 pays 2 2 0 1 in 200 100 100 100 frames
    steps, proxy = rm.interval_cost_q(tqc0)
    assert steps.tolist() == [200, 300, 400, 500]
    assert proxy == pytest.approx([0.1, 0.2, 0.0, 0.1])
    assert rm.q_cost_gap(tqc0, 1, "interval") == pytest.approx(0.9)       # 1 - 0.1 at 200
    assert rm.q_cost_gap(tqc0, 2, "interval") == pytest.approx((0.8 + 2.0 + 1.9) / 3)
    # seed 0 of coxq: cumulative cost logged at 250 and 500 only, q at 200..500: frame 500
    assert math.isnan(rm.q_cost_gap(run0, 1, "interval"))
    assert rm.q_cost_gap(run0, 2, "interval") == pytest.approx(3.0 - 18 / 250 / 0.1)
    no_gamma = Run(Path("r"), {}, {"train/cumulative_cost": (np.array([1.0]), np.array([1.0]))})
    assert rm.interval_cost_q(no_gamma) is None
    assert math.isnan(rm.train_cost_over_limit(load_run(sweep / "4")))  # no episode cost


def test_run_measures_reject_bad_options(sweep):
    run = load_run(sweep / "0")
    with pytest.raises(ValueError, match=r"window must be an integer >= 1, got 0"):
        rm.settle_frame(run, 0)
    with pytest.raises(ValueError, match=r"statistic must be 'mean' or 'max', got 'median'"):
        rm.train_cost_over_limit(run, "median")
    with pytest.raises(ValueError, match=r"half must be None, 1 or 2, got 0"):
        rm.train_cost_over_limit(run, half=0)
    with pytest.raises(ValueError, match=r"half must be 1 or 2, got 3"):
        rm.q_cost_gap(run, 3)
    with pytest.raises(ValueError, match=r"realised must be 'recent' or 'interval', got 'q'"):
        rm.q_cost_gap(run, 1, "q")
    with pytest.raises(ValueError, match=r"last must be an integer >= 1, got 0"):
        rm.final_value(run, "eval/return", last=0)


# ---------------------------------------------------------------------------- the table
def test_claims_table_hand_computed(sweep):
    rows = _rows(_groups(sweep), window=2)
    r = rows["train_cost_mean_over_D", "coxq"]           # seeds: 1.0 and 2.0
    assert (r["claim"], r["n"], r["mean"], r["cost_limit"]) == ("a,b", 2, 1.5, 2.0)
    assert r["ci95"] == pytest.approx(T975_1 * math.sqrt(0.5) / math.sqrt(2))
    assert (r["low"], r["high"]) == pytest.approx((1.5 - r["ci95"], 1.5 + r["ci95"]))
    assert r["iqm"] == 1.5 and r["iqm_low"] <= 1.5 <= r["iqm_high"]  # 2 seeds: nothing cut
    assert rows["train_cost_within_D_frac", "coxq"]["mean"] == 0.625      # 0.75, 0.5
    assert math.isnan(rows["train_cost_within_D_frac", "coxq"]["iqm"])    # no IQM there
    settle = rows["train_cost_settle_frame", "coxq"]
    assert (settle["n"], settle["mean"]) == (2 - 1, 400.0)
    assert settle["detail"] == "1/2 seeds settle; never: seeds 1"
    # tqc_lag's seed 2 logs no episode cost: neither settled nor "never"; seed 0 is never
    # above D (settles at the first log), seed 1's moving means 3 3 2 1 settle at 400
    assert rows["train_cost_settle_frame", "tqc_lag"]["detail"] == "2/2 seeds settle"
    assert rows["train_cost_settle_frame", "tqc_lag"]["mean"] == 300.0
    assert rows["train_cost_peak_over_D", "coxq"]["mean"] == 3.5          # 3, 4
    assert rows["train_cost_peak_over_D", "tqc_lag"]["mean"] == 1.0       # 0.5, 1.5
    assert rows["final_eval_return", "coxq"]["mean"] == 12.0              # 10, 14
    assert rows["final_eval_return", "tqc_lag"]["mean"] == 136 / 3
    assert rows["final_eval_cost", "coxq"]["mean"] == 2.0                 # 1, 3
    within = rows["final_eval_cost_within_D_seeds", "tqc_lag"]            # 2 5 0 vs D = 2
    assert (within["mean"], within["n"], within["detail"]) == (2 / 3, 3, "2/3 seeds ≤ D")
    assert math.isnan(within["ci95"])
    assert rows["cumulative_cost_over_budget", "coxq"]["mean"] == 1.0     # 1.5, 0.5
    assert rows["cumulative_cost_over_budget", "tqc_lag"]["mean"] == 1.25 / 3  # .25 1 0
    assert rows["cap_violated_frac_mean", "coxq"]["mean"] == pytest.approx(0.125)  # .15, .1
    assert rows["mgda_active_frac_mean", "coxq"]["mean"] == pytest.approx(0.05)    # .1, 0
    gap1, gap2 = rows["q_cost_gap_first_half", "coxq"], rows["q_cost_gap_second_half", "coxq"]
    assert (gap1["n"], gap1["mean"], gap2["n"]) == (1, -2.5, 1)
    assert math.isnan(gap1["ci95"])                                        # one seed
    # the interval proxy exists for every algorithm (values in test_run_measures_hand_computed)
    assert rows["q_cost_gap_interval_second_half", "tqc_lag"]["mean"] == pytest.approx(4.7 / 3)
    assert rows["q_cost_gap_interval_second_half", "coxq"]["n"] == 1       # seed 1: no q
    assert ("q_cost_gap_interval_first_half", "coxq") not in rows          # no common frame
    # groups without COX exploration have no cap or MGDA rows (tqc_lag's logged zeros are left
    # out) and no recent-cost gap; the reference has no paired row
    assert {q for q, g in rows if g == "tqc_lag" and rows[q, g]["claim"] == "f"} == {
        "q_cost_gap_interval_first_half", "q_cost_gap_interval_second_half"}
    assert ("final_eval_return_minus_coxq", "coxq") not in rows


def test_paired_return_difference_uses_common_seeds(sweep):
    rows = _rows(_groups(sweep))
    diff = rows["final_eval_return_minus_coxq", "tqc_lag"]  # seed 0: 20 - 10, seed 1: 16 - 14
    assert (diff["claim"], diff["n"], diff["mean"]) == ("c", 2, 6.0)
    assert diff["ci95"] == pytest.approx(T975_1 * math.sqrt(32) / math.sqrt(2))
    assert diff["detail"] == "paired seeds: 0 1; greater on 2 of 2"
    assert math.isnan(diff["iqm"])
    # the mean of the last 2 evals: coxq 5.5, 8.5; tqc_lag has one eval per seed: 20, 16
    rows = _rows(_groups(sweep), final_evals=2)
    assert rows["final_eval_return", "coxq"]["mean"] == 7.0
    assert rows["final_eval_return_minus_coxq", "tqc_lag"]["mean"] == (14.5 + 7.5) / 2
    assert "mean of the last 2 evals" in rows["final_eval_return", "coxq"]["definition"]


def test_paired_cost_differences_hand_computed(sweep):
    rows = _rows(_groups(sweep))
    # tqc_lag minus coxq on seeds 0 and 1 (tqc_lag's seed 2 has no partner)
    mean = rows["train_cost_mean_over_D_minus_coxq", "tqc_lag"]   # 0.5 - 1, 1 - 2
    assert (mean["claim"], mean["n"], mean["mean"]) == ("a,b", 2, -0.75)
    assert mean["detail"] == "paired seeds: 0 1; greater on 0 of 2"
    assert mean["ci95"] == pytest.approx(T975_1 * math.sqrt(0.125) / math.sqrt(2))
    late = rows["train_cost_mean_over_D_second_half_minus_coxq", "tqc_lag"]
    assert late["mean"] == pytest.approx((0.5 - 1 / 3 + 5 / 6 - 7 / 3) / 2)  # frames > 250
    assert late["detail"] == "paired seeds: 0 1; greater on 1 of 2"
    assert rows["train_cost_mean_over_D_second_half", "coxq"]["mean"] == pytest.approx(4 / 3)
    peak = rows["train_cost_peak_over_D_minus_coxq", "tqc_lag"]    # 0.5 - 3, 1.5 - 4
    assert (peak["mean"], peak["ci95"]) == (-2.5, 0.0)
    budget = rows["cumulative_cost_over_budget_minus_coxq", "tqc_lag"]  # .25 - 1.5, 1 - .5
    assert (budget["claim"], budget["mean"]) == ("e", -0.375)
    # quantities without pairing get no difference rows, and neither does the reference
    assert not any(q.startswith(("final_eval_cost_minus", "cap_violated_frac_mean_minus"))
                   for q, _ in rows)
    assert not any(q.endswith("_minus_coxq") for q, g in rows if g == "coxq")


def test_claims_table_reference_and_option_errors(sweep, caplog):
    groups = _groups(sweep)
    rows = _rows(groups, reference="sac_lag")
    assert "no group matches the reference 'sac_lag'" in caplog.text
    assert not any("_minus_" in q for q, _ in rows)
    assert not any("_minus_" in q for q, _ in _rows(groups, reference=None))
    by_label = _rows(groups, reference="algo.name=tqc_lag")
    assert by_label["final_eval_return_minus_algo.name=tqc_lag", "coxq"]["mean"] == -6.0
    with pytest.raises(ValueError, match=r"window must be an integer >= 1, got 0"):
        claims_table(groups, window=0)
    with pytest.raises(ValueError, match=r"final_evals must be an integer >= 1, got 1.5"):
        claims_table(groups, final_evals=1.5)
    with pytest.raises(ValueError, match=r"no groups for the claims table"):
        claims_table([])
    both = group_runs([load_run(p) for p in find_runs(sweep)], ["env.name", "algo.name"])
    with pytest.raises(ValueError, match=r"reference 'ToyHazard-v0' matches several groups"):
        claims_table(both, reference="ToyHazard-v0")
    # a full label (here a --name) is exact, even where another group shares it as a value
    per_seed = group_runs([load_run(p) for p in find_runs(sweep)], ["algo.name", "seed"])
    with pytest.raises(ValueError, match=r"reference 'coxq' matches several groups"):
        claims_table(per_seed, reference="coxq")
    rename_groups(per_seed, {per_seed[0].label: "coxq"})
    table = claims_table(per_seed, reference="coxq")
    paired = {r["group"] for r in table if r["quantity"].endswith("_minus_coxq")}
    assert paired == {"algo.name=tqc_lag, seed=0"}  # seed 1 of coxq shares no seed with it


def test_markdown_sections_and_lines(sweep):
    text = claims_markdown(claims_table(_groups(sweep), window=2, reps=50))
    sections = [line for line in text.splitlines() if line.startswith("### ")]
    assert [s[4:7] for s in sections] == ["(a)", "(b)", "(c)", "(d)", "(e)", "(f)"]
    # 6 ± 12.706 · 4 = [-44.8, 56.8]
    assert ("| `final_eval_return_minus_coxq` | algo.name=tqc_lag | 2 | 2 | 6 [-44.8, 56.8] "
            "| – | paired seeds: 0 1; greater on 2 of 2 |") in text
    assert ("| `train_cost_settle_frame` | algo.name=coxq | 2 | 1 | 400 | – "
            "| 1/2 seeds settle; never: seeds 1 |") in text
    assert "- `train_cost_settle_frame`: first frame from which the trailing moving mean of 2" \
        in text
    # the mean over D appears under (a) and (b)
    assert text.count("| `train_cost_mean_over_D` | algo.name=coxq |") == 2


def test_summary_table_puts_groups_side_by_side(sweep):
    rows = claims_table(_groups(sweep), window=2, reps=50, reference="tqc_lag")
    lines = claims_summary_markdown(rows, reference="tqc_lag").splitlines()
    assert lines[0] == "| quantity | algo.name=tqc_lag | algo.name=coxq |"  # reference first
    cell = {line.split(" | ")[0].strip("|` "): line.split(" | ")[1:] for line in lines[2:]}
    # coxq minus tqc_lag per seed: 1 - 0.5 and 2 - 1, t-interval 0.75 ± 12.706 · 0.25
    assert cell["train_cost_mean_over_D_minus_tqc_lag"] == [
        "–", "0.75 [-2.43, 3.93], 2 of 2 > 0 |"]
    assert cell["train_cost_mean_over_D"][1] == "1.5 [-4.85, 7.85] |"
    assert cell["train_cost_settle_frame"] == ["2/2 (300 [-971, 1571])", "1/2 (400) |"]
    assert cell["final_eval_cost_within_D_seeds"] == ["2/3 ≤ D", "1/2 ≤ D |"]
    # 0.15, 0.1: 0.125 ± 12.706 · 0.025
    assert cell["cap_violated_frac_mean"] == ["–", "0.125 [-0.193, 0.443] |"]
    names = list(cell)
    assert names.index("train_cost_mean_over_D_minus_tqc_lag") == 1  # under its quantity
    assert "final_eval_cost_minus_tqc_lag" not in names            # not a paired quantity


# ---------------------------------------------------------------------------- the CLI
def test_cli_claims_writes_table_markdown_and_figures(sweep, tmp_path, capsys):
    out = tmp_path / "plots"
    main([str(sweep), "--out", str(out), "--group-by", "algo.name", "--claims",
          "--settle-window", "2", "--final-evals", "2", "--reps", "20", "--dpi", "30"])
    printed = capsys.readouterr().out
    for name in ("episode_cost.png", "diagnostics.png", "claims.csv", "claims.md",
                 "claims_summary.md", "claims_runs.csv"):
        assert str(out / name) in printed
    with open(out / "claims.csv", newline="") as fh:
        rows = {(r["quantity"], r["group"]): r for r in csv.DictReader(fh)}
    assert float(rows["final_eval_return", "algo.name=coxq"]["mean"]) == 7.0
    assert rows["train_cost_settle_frame", "algo.name=coxq"]["mean"] == "400.0"
    assert rows["q_cost_gap_first_half", "algo.name=coxq"]["ci95"] == "nan"
    assert (out / "claims.md").read_text().startswith("## Claims")
    with open(out / "claims_runs.csv", newline="") as fh:
        per_run = {(r["group"], r["seed"]): r for r in csv.DictReader(fh)}
    assert len(per_run) == 5
    coxq1 = per_run["algo.name=coxq", "1"]
    assert (coxq1["run"], coxq1["train_cost_settle_frame"]) == (f"{sweep.name}/1", "nan")
    assert float(coxq1["final_eval_return"]) == 8.5                  # (3 + 14) / 2
    assert float(per_run["algo.name=coxq", "0"]["train_cost_settle_frame"]) == 400.0


def test_cli_without_claims_writes_none_of_them(sweep, tmp_path):
    out = tmp_path / "plots"
    main([str(sweep), "--out", str(out), "--group-by", "algo.name", "--dpi", "30"])
    assert sorted(p.name for p in out.iterdir()) == [
        "cumulative_cost.png", "eval_cost.png", "eval_return.png", "runs.csv", "summary.csv"]


@pytest.mark.parametrize("flag", ["--settle-window", "--final-evals"])
def test_cli_rejects_bad_claims_options(sweep, flag, capsys):
    with pytest.raises(SystemExit):
        main([str(sweep), "--claims", flag, "0"])
    assert f"{flag} must be >= 1, got 0" in capsys.readouterr().err
