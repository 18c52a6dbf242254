"""coxq-plot (coxq_torchrl.analysis) on synthetic run dirs: discovery, loading, grouping,
aggregation, figures, tables, CLI."""

from __future__ import annotations

import csv
import logging
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from toy_run import write_run

from coxq_torchrl import analysis
from coxq_torchrl.analysis import (
    aggregate,
    find_runs,
    group_runs,
    load_run,
    make_figures,
    plot_groups,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Two seeds with known series (frames -> value); hand-computed results in the tests.
SEED0 = {
    "eval/return": [(500, 1.0), (1000, 2.0), (1500, 3.0)],
    "eval/cost": [(500, 0.0), (1000, 1.0), (1500, 2.0)],
    "train/cumulative_cost": [(250, 0.0), (500, 5.0), (750, 10.0), (1000, 20.0)],
    "train/budget_cumulative": [(250, 2.0), (500, 4.0), (750, 6.0), (1000, 8.0)],
    "train/episodes": [(250, 1.0), (500, 2.0), (750, 3.0), (1000, 4.0)],
}
SEED1 = {
    "eval/return": [(500, 3.0), (1000, 4.0), (1500, 9.0)],
    "eval/cost": [(500, 4.0), (1000, 3.0), (1500, 2.0)],
    "train/cumulative_cost": [(250, 0.0), (500, 1.0), (750, 2.0), (1000, 4.0)],
    "train/budget_cumulative": [(250, 2.0), (500, 4.0), (750, 6.0), (1000, 10.0)],
    "train/episodes": [(250, 1.0), (500, 2.0), (750, 3.0), (1000, 5.0)],
}


def make_run(run_dir: Path, metrics: dict, *, seed: int = 0, algo: str = "coxq",
             episode_cost_limit: float = 2.0, **top) -> Path:
    """A run dir as train_coxq.py writes it: .hydra/config.yaml and metrics.csv."""
    cfg = {
        "env": {"name": "ToyHazard-v0", "episode_cost_limit": episode_cost_limit, "horizon": 50,
                "kwargs": {}},
        "algo": {"name": algo, "loss": "tqc_cost" if algo == "coxq" else "tqc",
                 "hidden": [32, 32]},
        "seed": seed, "device": "cpu", "threads": 1, "frames": 1500,
        "logger": {"backend": "csv", "log_every_frames": 250, "exp_name": None},
        "checkpoint": {"every_frames": 0, "resume": None},
        "progress_bar": False,
        **top,
    }
    return write_run(run_dir, cfg, metrics)


@pytest.fixture
def two_seeds(tmp_path):
    sweep = tmp_path / "multirun" / "2026-12-13" / "10-00-00"
    make_run(sweep / "0", SEED0, seed=0)
    make_run(sweep / "1", SEED1, seed=1)
    return sweep


def _groups(*paths, group_by=None):
    return group_runs([load_run(p) for p in find_runs(paths)], group_by)


# ---------------------------------------------------------------------------- discovery
def test_find_runs_multirun_and_nested_layouts(tmp_path):
    sweep = tmp_path / "multirun" / "2026-12-13" / "10-00-00"
    for job in range(11):
        make_run(sweep / str(job), SEED0, seed=job)
    single = make_run(tmp_path / "outputs" / "2026-12-14" / "09-30-00", SEED0)
    # the hydra dir of a resume call: config but no metrics.csv -> not a run
    (tmp_path / "outputs" / "2026-12-15" / "08-00-00" / ".hydra").mkdir(parents=True)
    (tmp_path / "outputs" / "2026-12-15" / "08-00-00" / ".hydra" / "config.yaml").write_text("a: 1")
    make_run(tmp_path / ".hidden" / "run", SEED0)  # hidden dirs are not searched

    found = find_runs([tmp_path])
    assert found == [(sweep / str(j)).resolve() for j in range(11)] + [single.resolve()]
    # a run dir itself, a sweep dir, overlapping paths (deduplicated), a str path
    assert find_runs([sweep / "3"]) == [(sweep / "3").resolve()]
    assert len(find_runs([sweep, sweep / "3", str(tmp_path / "multirun")])) == 11
    assert find_runs(str(tmp_path / "outputs")) == [single.resolve()]


def test_find_runs_errors(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        find_runs([tmp_path / "missing"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no run directories found"):
        find_runs([tmp_path / "empty"])
    with pytest.raises(ValueError, match="no paths given"):
        find_runs([])
    cfg_only = tmp_path / "cfg_only"
    (cfg_only / ".hydra").mkdir(parents=True)
    (cfg_only / ".hydra" / "config.yaml").write_text("seed: 0\n")
    with pytest.raises(ValueError, match=r"1 dir\(s\) have .hydra/config.yaml but no metrics.csv"):
        find_runs([cfg_only])
    # one good path does not hide a bad one
    make_run(tmp_path / "run", SEED0)
    with pytest.raises(ValueError, match="empty"):
        find_runs([tmp_path / "run", tmp_path / "empty"])
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        find_runs([tmp_path / "file.txt"])


# ---------------------------------------------------------------------------- loading
def test_load_run_reads_config_and_slash_named_metrics(two_seeds, caplog):
    csv_path = two_seeds / "0" / "metrics.csv"
    # repeated step (keep the last), a NaN (dropped), a torn last line (warned, dropped)
    with csv_path.open("a") as fh:
        fh.write("2,loss/x,5.0\n1,loss/x,1.0\n2,loss/x,6.0\n3,loss/x,nan\n4,loss/x")
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.analysis"):
        run = load_run(two_seeds / "0")
    assert "malformed" in caplog.text
    assert run.seed == 0 and run.episode_cost_limit == 2.0 and run.get("algo.name") == "coxq"
    assert run.get("algo.hidden") == [32, 32] and run.get("no.such", "d") == "d"
    assert set(run.metrics) == set(SEED0) | {"loss/x"}
    steps, values = run.series("eval/return")
    assert steps.tolist() == [500, 1000, 1500] and values.tolist() == [1.0, 2.0, 3.0]
    assert run.series("loss/x")[0].tolist() == [1, 2]
    assert run.series("loss/x")[1].tolist() == [1.0, 6.0]
    assert run.series("eval/episode_length") is None


def test_load_run_errors(tmp_path):
    with pytest.raises(ValueError, match="not a run dir"):
        load_run(tmp_path)
    run = make_run(tmp_path / "run", {})
    with pytest.raises(ValueError, match="no logged scalar in metrics.csv"):
        load_run(run)
    (run / "metrics.csv").write_text("step,value\n1,2\n")
    with pytest.raises(ValueError, match="expected the header frames,metric,value"):
        load_run(run)
    # a run from before metrics.csv: only the CSV logger's files
    old = tmp_path / "old"
    (old / ".hydra").mkdir(parents=True)
    (old / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (old / "logs" / "exp" / "scalars").mkdir(parents=True)
    with pytest.raises(ValueError, match="predates metrics.csv"):
        load_run(old)


# ---------------------------------------------------------------------------- grouping
def test_seed_only_differences_form_one_group(tmp_path):
    make_run(tmp_path / "a", SEED0, seed=0)
    # bookkeeping keys differ too: still the same experiment
    make_run(tmp_path / "b", SEED1, seed=1, threads=2, device="cuda", progress_bar=True)
    (group,) = _groups(tmp_path)
    assert group.label == "algo.name=coxq, env.name=ToyHazard-v0"
    assert group.seeds == [0, 1] and len(group.runs) == 2
    assert group.values["env.episode_cost_limit"] == 2.0 and "seed" not in group.values


def test_runs_of_a_group_are_in_seed_order(tmp_path):
    make_run(tmp_path / "sweep_s12" / "0", SEED0, seed=1)
    make_run(tmp_path / "sweep_s12" / "1", SEED1, seed=2)
    make_run(tmp_path / "sweep_s3" / "0", SEED0, seed=3)   # found before sweep_s12
    make_run(tmp_path / "sweep_s0" / "0", SEED1, seed=0)
    (group,) = _groups(tmp_path)
    assert group.seeds == [0, 1, 2, 3]


def test_algorithms_form_two_groups_labelled_by_name(tmp_path):
    for i, (algo, seed) in enumerate([("coxq", 0), ("tqc_lag", 0), ("coxq", 1), ("tqc_lag", 1)]):
        make_run(tmp_path / str(i), SEED0 if seed == 0 else SEED1, seed=seed, algo=algo)
    groups = _groups(tmp_path)
    # algo.loss differs as well, but algo.name alone tells the groups apart
    assert [g.label for g in groups] == ["algo.name=coxq", "algo.name=tqc_lag"]
    assert [g.seeds for g in groups] == [[0, 1], [0, 1]]
    assert [g.label for g in _groups(tmp_path, group_by=["algo.loss"])] == [
        "algo.loss=tqc_cost", "algo.loss=tqc"]
    (everything,) = _groups(tmp_path, group_by=[])
    assert everything.label == "all runs" and len(everything.runs) == 4
    (by_env,) = _groups(tmp_path, group_by=["env.name"])
    assert by_env.label == "env.name=ToyHazard-v0"
    with pytest.raises(ValueError, match="unknown group-by key 'algo.nme'"):
        _groups(tmp_path, group_by=["algo.nme"])
    with pytest.raises(ValueError, match="no runs"):
        group_runs([])


def test_label_keeps_every_key_needed(tmp_path):
    make_run(tmp_path / "0", SEED0, algo="coxq", frames=1500)
    make_run(tmp_path / "1", SEED0, algo="coxq", frames=3000)
    make_run(tmp_path / "2", SEED0, algo="tqc_lag", frames=1500)
    assert [g.label for g in _groups(tmp_path)] == [
        "algo.name=coxq, frames=1500", "algo.name=coxq, frames=3000",
        "algo.name=tqc_lag, frames=1500"]


# ---------------------------------------------------------------------------- aggregation
def test_aggregate_aligned_seeds_minmax_and_std():
    a = (np.array([0.0, 10.0, 20.0]), np.array([1.0, 2.0, 3.0]))
    b = (np.array([0.0, 10.0, 20.0]), np.array([3.0, 4.0, 9.0]))
    agg = aggregate([a, b])
    assert agg.n == 2 and agg.band == "minmax"
    assert agg.steps.tolist() == [0, 10, 20]
    assert agg.mean.tolist() == [2.0, 3.0, 6.0]
    assert agg.lower.tolist() == [1.0, 2.0, 3.0] and agg.upper.tolist() == [3.0, 4.0, 9.0]
    agg = aggregate([a, b], band="std")  # population std: 1, 1, 3
    assert agg.lower.tolist() == [1.0, 2.0, 3.0] and agg.upper.tolist() == [3.0, 4.0, 9.0]
    c = (np.array([0.0, 10.0, 20.0]), np.array([2.0, 3.0, 6.0]))
    agg = aggregate([a, b, c], band="std")
    std = math.sqrt(2 / 3)  # values 1, 3, 2 around mean 2
    assert agg.mean[0] == pytest.approx(2.0) and agg.upper[0] == pytest.approx(2.0 + std)


def test_aggregate_interpolates_on_the_common_range():
    a = (np.array([0.0, 10.0]), np.array([0.0, 10.0]))
    b = (np.array([5.0, 15.0, 30.0]), np.array([1.0, 3.0, 0.0]))
    agg = aggregate([a, b])
    # common range [5, 10]; union steps in it: 5, 10; a(5)=5, a(10)=10; b(10)=2
    assert agg.steps.tolist() == [5.0, 10.0]
    assert agg.mean.tolist() == [3.0, 6.0]
    assert agg.lower.tolist() == [1.0, 2.0] and agg.upper.tolist() == [5.0, 10.0]
    with pytest.raises(ValueError, match="do not overlap"):
        aggregate([(np.array([0.0, 1.0]), np.zeros(2)), (np.array([2.0, 3.0]), np.zeros(2))])
    with pytest.raises(ValueError, match="unknown band"):
        aggregate([a], band="iqr")
    with pytest.raises(ValueError, match="no series"):
        aggregate([])


# ---------------------------------------------------------------------------- figures
def _line(ax, label_start):
    (line,) = [ln for ln in ax.get_lines() if str(ln.get_label()).startswith(label_start)]
    return line


def test_figures_hold_mean_band_and_limit_line(two_seeds):
    pytest.importorskip("matplotlib")
    figs = make_figures(_groups(two_seeds))
    assert list(figs) == ["eval_return.png", "eval_cost.png", "cumulative_cost.png"]

    ax = figs["eval_return.png"].axes[0]
    mean = _line(ax, "algo.name=coxq")
    assert mean.get_label().endswith("(n=2)")
    assert list(mean.get_xdata()) == [500, 1000, 1500]
    assert list(mean.get_ydata()) == [2.0, 3.0, 6.0]
    (band,) = ax.collections  # the shaded min-max band
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.min() == 1.0 and ys.max() == 9.0
    assert "min–max" in ax.get_title()
    assert ax.get_xlabel().startswith("frames")

    ax = figs["eval_cost.png"].axes[0]
    limit = _line(ax, "cost limit D = 2")
    assert list(limit.get_ydata()) == [2.0, 2.0] and limit.get_linestyle() == "--"
    assert list(_line(ax, "algo.name").get_ydata()) == [2.0, 2.0, 2.0]

    ax = figs["cumulative_cost.png"].axes[0]
    assert list(_line(ax, "algo.name=coxq, env.name=ToyHazard-v0 (n=2)").get_ydata()) == [
        0.0, 3.0, 6.0, 12.0]
    budget = _line(ax, "algo.name=coxq, env.name=ToyHazard-v0: budget")
    assert budget.get_linestyle() == "--" and list(budget.get_ydata()) == [2.0, 4.0, 6.0, 9.0]

    std = make_figures(_groups(two_seeds), band="std")["eval_return.png"].axes[0]
    assert "± std" in std.get_title()


def test_one_limit_line_per_distinct_limit(tmp_path):
    pytest.importorskip("matplotlib")
    make_run(tmp_path / "a", SEED0, episode_cost_limit=2.0)
    make_run(tmp_path / "b", SEED0, episode_cost_limit=25.0)
    groups = _groups(tmp_path)
    assert [g.label for g in groups] == [
        "env.episode_cost_limit=2.0", "env.episode_cost_limit=25.0"]
    ax = make_figures(groups)["eval_cost.png"].axes[0]
    limits = sorted(ln.get_ydata()[0] for ln in ax.get_lines()
                    if str(ln.get_label()).startswith("cost limit"))
    assert limits == [2.0, 25.0]


def test_plot_groups_writes_pngs_and_exact_summary(two_seeds, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "plots"
    written = plot_groups(_groups(two_seeds), out, dpi=40)
    assert [p.name for p in written] == [
        "eval_return.png", "eval_cost.png", "cumulative_cost.png", "summary.csv", "runs.csv"]
    assert sorted(p.name for p in out.glob("*.png")) == [
        "cumulative_cost.png", "eval_cost.png", "eval_return.png"]
    for png in written[:3]:
        data = png.read_bytes()
        assert len(data) > 1000 and data.startswith(PNG_MAGIC)

    (row,) = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert row["group"] == "algo.name=coxq, env.name=ToyHazard-v0"
    assert row["n_seeds"] == "2" and row["seeds"] == "0 1"
    assert float(row["cost_limit"]) == 2.0 and row["final_frames"] == "1500"
    assert float(row["final_eval_return_mean"]) == 6.0   # (3 + 9) / 2
    assert float(row["final_eval_return_std"]) == 3.0    # population std of 3, 9
    assert float(row["final_eval_cost_mean"]) == 2.0     # (2 + 2) / 2
    assert float(row["final_eval_cost_std"]) == 0.0
    assert float(row["final_cumulative_cost_mean"]) == 12.0  # (20 + 4) / 2
    assert float(row["final_cumulative_cost_std"]) == 8.0
    assert float(row["final_budget_cumulative_mean"]) == 9.0  # (8 + 10) / 2
    # 95 % t-interval half-width, n = 2: t_{0.975, 1} · s / √2 with s = |a - b| / √2
    assert float(row["final_eval_return_ci95"]) == pytest.approx(12.706205 * 6 / 2)
    assert float(row["final_eval_cost_ci95"]) == 0.0
    assert float(row["final_cumulative_cost_ci95"]) == pytest.approx(12.706205 * 16 / 2)
    assert math.isnan(float(row["peak_train_episode_cost_mean"]))  # not logged
    assert math.isnan(float(row["loop_time_s_mean"]))

    runs = list(csv.DictReader((out / "runs.csv").read_text().splitlines()))
    assert [(r["seed"], float(r["final_eval_return"]), float(r["final_cumulative_cost"]),
             float(r["final_budget_cumulative"])) for r in runs] == [
        ("0", 3.0, 20.0, 8.0), ("1", 9.0, 4.0, 10.0)]
    assert {r["group"] for r in runs} == {row["group"]}
    assert math.isnan(float(runs[0]["final_eval_episode_length"]))  # not logged


# ---------------------------------------------------------------------------- statistics
def test_ci95_halfwidth_hand_computed():
    # 1, 2, 3: mean 2, s = 1, t_{0.975, 2} = 4.302653 -> 4.302653 / √3
    assert analysis.ci95_halfwidth([1.0, 2.0, 3.0]) == pytest.approx(2.484138, abs=1e-6)
    # 2 4 4 4 5 5 7 9: mean 5, s = √(32 / 7), t_{0.975, 7} = 2.364624
    assert analysis.ci95_halfwidth([2, 4, 4, 4, 5, 5, 7, 9]) == pytest.approx(
        2.364624 * math.sqrt(32 / 7) / math.sqrt(8))
    assert analysis.ci95_halfwidth([5.0, 5.0]) == 0.0
    assert math.isnan(analysis.ci95_halfwidth([1.0]))
    assert math.isnan(analysis.ci95_halfwidth([]))


def test_t_quantile_975_matches_standard_tables():
    # t_{0.975, df} from printed Student-t tables (6 digits)
    for df, t in ((1, 12.706205), (9, 2.262157), (30, 2.042272), (40, 2.021075),
                  (120, 1.979930)):
        assert analysis.t_quantile_975(df) == pytest.approx(t, abs=1e-6)
    assert analysis.t_quantile_975(10**6) == pytest.approx(1.959964, abs=1e-5)  # the normal's
    for bad in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match=r"df must be an integer >= 1, got"):
            analysis.t_quantile_975(bad)


def test_peak_episode_cost_after_warmup_and_loop_time(tmp_path):
    metrics = {
        **SEED0,
        "train/episode_cost": [(250, 40.0), (500, 3.0), (750, 7.0), (1000, 1.0)],
        "time/collect_s": [(500, 1.0), (1000, 2.0)],
        "time/update_s": [(500, 5.0), (1000, 10.5)],
        "time/eval_s": [(500, 0.0), (1000, 0.5)],
    }
    make_run(tmp_path / "0", metrics, collector={"warmup_frames": 250})
    (row,) = analysis.summarize(_groups(tmp_path))
    assert row["peak_train_episode_cost_mean"] == 7.0  # the 40 at step 250 is warm-up
    assert row["loop_time_s_mean"] == 13.0             # 2 + 10.5 + 0.5
    assert math.isnan(row["final_eval_return_ci95"])   # one run


# ---------------------------------------------------------------------------- missing data
def test_run_without_a_metric_is_left_out_of_that_figure(tmp_path, caplog):
    pytest.importorskip("matplotlib")
    make_run(tmp_path / "0", SEED0, seed=0)
    no_eval = {k: v for k, v in SEED1.items() if not k.startswith("eval/")}
    make_run(tmp_path / "1", no_eval, seed=1)
    groups = _groups(tmp_path)
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.analysis"):
        figs = make_figures(groups)
    assert "no 'eval/return'; left out of eval_return.png" in caplog.text
    mean = _line(figs["eval_return.png"].axes[0], "algo.name")
    assert mean.get_label().endswith("(n=1)") and list(mean.get_ydata()) == [1.0, 2.0, 3.0]
    assert _line(figs["cumulative_cost.png"].axes[0], "algo.name=coxq, env.name=ToyHazard-v0 (n=2)")
    (row,) = analysis.summarize(groups)
    assert row["n_seeds"] == 2 and row["final_eval_return_mean"] == 3.0


def test_metric_in_no_run_is_an_error(tmp_path):
    pytest.importorskip("matplotlib")
    make_run(tmp_path / "0", {k: v for k, v in SEED0.items() if k != "eval/cost"})
    with pytest.raises(ValueError, match="no run has the metric 'eval/cost'.*eval_cost.png"):
        make_figures(_groups(tmp_path))


def test_budget_falls_back_to_limit_times_episodes(tmp_path):
    pytest.importorskip("matplotlib")
    make_run(tmp_path / "0", {k: v for k, v in SEED1.items() if k != "train/budget_cumulative"})
    ax = make_figures(_groups(tmp_path))["cumulative_cost.png"].axes[0]
    assert list(_line(ax, "algo.name=coxq, env.name=ToyHazard-v0: budget").get_ydata()) == [
        2.0, 4.0, 6.0, 10.0]


def test_missing_matplotlib_names_the_extra(two_seeds, monkeypatch, tmp_path):
    for name in [m for m in sys.modules if m == "matplotlib" or m.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(ImportError, match=r"pip install coxq-torchrl\[plot\]"):
        make_figures(_groups(two_seeds))
    with pytest.raises(SystemExit, match=r"coxq-torchrl\[plot\]"):
        analysis.main([str(two_seeds), "--out", str(tmp_path / "p")])


# ---------------------------------------------------------------------------- CLI
def test_cli_writes_files_and_lists_them(two_seeds, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    analysis.main([str(two_seeds.parent.parent), "--out", str(out), "--dpi", "40",
               "--group-by", "algo.name", "--band", "std"])
    printed = capsys.readouterr().out
    assert "2 run(s), 1 group(s)" in printed
    for name in ("eval_return.png", "eval_cost.png", "cumulative_cost.png", "summary.csv",
                 "runs.csv"):
        assert str(out / name) in printed and (out / name).stat().st_size > 0
    (row,) = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert row["group"] == "algo.name=coxq"


def test_cli_errors_exit_with_a_message(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="coxq-plot: error: .*no run directories found"):
        analysis.main([str(tmp_path / "empty")])
    with pytest.raises(SystemExit, match="no such file"):
        analysis.main([str(tmp_path / "nope")])
    make_run(tmp_path / "run", SEED0)
    with pytest.raises(SystemExit, match="unknown group-by key"):
        analysis.main([str(tmp_path / "run"), "--group-by", "nope", "--out", str(tmp_path / "p")])
    with pytest.raises(SystemExit):  # argparse: at least one path
        analysis.main([])


# ---------------------------------------------------------------------------- aggregate (IQM)
def _task_run(path, algo, seed, task, limit, ret, cost, cum, budget, last=1500, kwargs=None):
    env = {"name": task, "episode_cost_limit": limit, "horizon": 50, "kwargs": kwargs or {}}
    # episode costs per log interval after the 500 warm-up frames (the one at 500 is warm-up):
    # a mean of cum / 5 per interval
    episodes = [(500, 99.0), (1000, 0.1 * cum), (last, 0.3 * cum)]
    metrics = {"eval/return": [(last, ret)], "eval/cost": [(last, cost)],
               "train/cumulative_cost": [(last, cum)], "train/budget_cumulative": [(last, budget)],
               "train/episode_cost": episodes}
    return make_run(path, metrics, seed=seed, algo=algo, env=env,
                    collector={"warmup_frames": 500})


def _two_methods_two_tasks(root):
    # (algo, seed, task, D, eval return, eval cost, cumulative cost, budget)
    table = [
        ("coxq", 0, "T1", 2.0, 0.0, 2.0, 5.0, 10.0), ("coxq", 1, "T1", 2.0, 10.0, 4.0, 10.0, 10.0),
        ("coxq", 0, "T2", 4.0, 100.0, 4.0, 2.0, 4.0), ("coxq", 1, "T2", 4.0, 300.0, 8.0, 3.0, 4.0),
        ("orac", 0, "T1", 2.0, 5.0, 1.0, 30.0, 10.0), ("orac", 1, "T1", 2.0, 20.0, 3.0, 20.0, 10.0),
        ("orac", 0, "T2", 4.0, 200.0, 2.0, 8.0, 4.0), ("orac", 1, "T2", 4.0, 500.0, 6.0, 4.0, 4.0),
    ]
    for i, row in enumerate(table):
        # one orac run goes on to 2000 frames: the method's final_frames is its longest run's
        _task_run(root / str(i), *row, last=2000 if i == 7 else 1500)
    return _groups(root)


def test_aggregate_table_iqm_over_tasks_and_seeds_hand_computed(tmp_path):
    groups = _two_methods_two_tasks(tmp_path)
    assert len(groups) == 4  # algo x task
    rows = analysis.aggregate_table(groups, reps=2000, seed=0)
    assert [r["method"] for r in rows] == ["coxq", "orac"]
    coxq, orac = rows
    assert coxq["n_tasks"] == 2 and coxq["n_runs"] == 4 and coxq["tasks"] == "T1 T2"
    assert coxq["final_frames"] == 1500 and orac["final_frames"] == 2000
    # eval cost / D: coxq 1, 2 (T1) and 1, 2 (T2): IQM of 1 1 2 2 = 1.5; orac 0.5 1.5 0.5 1.5 -> 1
    assert coxq["eval_cost_over_limit_iqm"] == 1.5 and orac["eval_cost_over_limit_iqm"] == 1.0
    # cost / budget: coxq 0.5 1 0.5 0.75 -> mean(0.5, 0.75) = 0.625; orac 3 2 2 1 -> 2
    assert coxq["cost_over_budget_iqm"] == 0.625 and orac["cost_over_budget_iqm"] == 2.0
    # returns min-max normalised per task over both methods: T1 over [0, 20], T2 over [100, 500]
    # coxq 0, 0.5, 0, 0.5 -> 0.25; orac 0.25, 1, 0.25, 1 -> mean(0.25, 1) = 0.625
    assert coxq["eval_return_norm_iqm"] == 0.25 and orac["eval_return_norm_iqm"] == 0.625
    # episode cost after the warm-up / D = (0.2 cum) / D: coxq 0.5 1 (T1) 0.1 0.15 (T2) ->
    # mean(0.15, 0.5) = 0.325; orac 3 2 0.4 0.2 -> mean(0.4, 2) = 1.2 (the 99 is warm-up)
    assert coxq["train_cost_over_limit_iqm"] == pytest.approx(0.325)
    assert orac["train_cost_over_limit_iqm"] == pytest.approx(1.2)
    for row in rows:
        for score in ("eval_return_norm", "eval_cost_over_limit", "cost_over_budget",
                      "train_cost_over_limit"):
            assert row[f"{score}_low"] <= row[f"{score}_iqm"] <= row[f"{score}_high"]
    # seeds resampled within each task: coxq's cost / D is 1 or 2 in both tasks
    assert coxq["eval_cost_over_limit_low"] == 1.0 and coxq["eval_cost_over_limit_high"] == 2.0
    assert analysis.aggregate_table(groups, reps=2000, seed=0) == rows


def test_aggregate_table_errors(tmp_path):
    groups = _two_methods_two_tasks(tmp_path / "ok")
    extra = _task_run(tmp_path / "ok" / "8", "coxq", 2, "T1", 2.0, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match=r"method 'coxq': its tasks have different numbers of "
                                         r"runs \(\{'T1': 3, 'T2': 2\}\)"):
        analysis.aggregate_table(_groups(tmp_path / "ok"), reps=10)
    extra.joinpath("metrics.csv").write_text("frames,metric,value\n1500,eval/return,1.0\n")
    with pytest.raises(ValueError, match="needs each run's final eval/return.*missing in ok/8"):
        analysis.aggregate_table(_groups(tmp_path / "ok"), reps=10)
    with pytest.raises(ValueError, match=r"no 'algo.variant' in its config"):
        analysis.aggregate_table(groups, method_key="algo.variant", reps=10)


def test_cli_aggregate_writes_aggregate_csv(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    _two_methods_two_tasks(tmp_path / "runs")
    out = tmp_path / "out"
    analysis.main([str(tmp_path / "runs"), "--out", str(out), "--dpi", "30", "--aggregate",
                   "--reps", "500", "--bootstrap-seed", "3"])
    printed = capsys.readouterr().out
    assert str(out / "aggregate.csv") in printed and str(out / "aggregate_curves.png") in printed
    assert (out / "aggregate_curves.png").read_bytes()[:8] == PNG_MAGIC
    rows = list(csv.DictReader((out / "aggregate.csv").read_text().splitlines()))
    assert [r["method"] for r in rows] == ["coxq", "orac"]
    assert float(rows[0]["cost_over_budget_iqm"]) == 0.625
    assert rows[0]["n_runs"] == "4"
    with pytest.raises(SystemExit):  # argparse: --reps must be >= 1
        analysis.main([str(tmp_path / "runs"), "--aggregate", "--reps", "0"])


def _lines(ax) -> dict:
    """label -> (x, y) of an axes' lines."""
    return {ln.get_label(): (np.asarray(ln.get_xdata(), dtype=float).tolist(),
                             np.asarray(ln.get_ydata(), dtype=float).tolist())
            for ln in ax.get_lines()}


def test_aggregate_curves_pool_each_method_over_its_tasks(tmp_path, caplog):
    pytest.importorskip("matplotlib")
    from coxq_torchrl.analysis import make_aggregate_figures

    groups = _two_methods_two_tasks(tmp_path)  # 4 groups (algo x task), 2 methods
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.analysis"):
        fig = make_aggregate_figures(groups)["aggregate_curves.png"]
    cost, zoom, budget, ret = fig.axes
    both = ["coxq (2 tasks, n=4)", "orac (2 tasks, n=4)"]
    for ax in (cost, zoom):  # one line per method, not per group
        assert [k for k in _lines(ax) if "task" in k] == both
    for ax in fig.axes:
        assert ax.get_xscale() == "linear"  # 1500 and 2000 frames: not far apart
    # orac's runs log their one budget and eval point at 1500 and (run 7) 2000 frames: no
    # common step, so orac is left out of those two panels, with a warning
    for ax in (budget, ret):
        assert [k for k in _lines(ax) if "task" in k] == both[:1]
    assert "method orac: the seeds' step ranges do not overlap" in caplog.text
    # episode cost / D after the 500 warm-up frames, at 1000: 0.1 cum / D = 0.25 0.5 (T1)
    # 0.05 0.075 (T2) -> IQM (0.075 + 0.25) / 2; at 1500: three times that
    steps, values = _lines(cost)["coxq (2 tasks, n=4)"]
    assert steps == [1000.0, 1500.0]
    assert values == pytest.approx([0.1625, 0.4875])
    assert _lines(cost)["D"][1] == [1.0, 1.0] and zoom.get_ylim()[1] == 3.0
    # cost / budget at the last step: aggregate.csv's cost_over_budget (IQM 0.625)
    assert _lines(budget)["coxq (2 tasks, n=4)"] == ([1500.0], [0.625])
    # returns normalised per task as aggregate.csv's eval_return_norm: coxq 0, 0.5, 0, 0.5
    assert _lines(ret)["coxq (2 tasks, n=4)"] == ([1500.0], [0.25])
    assert "D" not in _lines(ret)


def test_aggregate_curves_log_axis_warnings_and_errors(tmp_path, caplog):
    pytest.importorskip("matplotlib")
    from coxq_torchrl.analysis import make_aggregate_figures

    # a method with ten times the frames puts the frame axis on a log scale
    _task_run(tmp_path / "a" / "0", "coxq", 0, "T1", 2.0, 1.0, 0.0, 1.0, 2.0)
    _task_run(tmp_path / "a" / "1", "cppo_pid", 0, "T1", 2.0, 3.0, 0.0, 9.0, 2.0, last=15000)
    fig = make_aggregate_figures(_groups(tmp_path / "a"))["aggregate_curves.png"]
    assert {ax.get_xscale() for ax in fig.axes} == {"log"}
    assert "log scale" in fig.axes[0].get_xlabel()
    # a run without a budget is left out of that panel only, with a warning naming it
    bare = _task_run(tmp_path / "b" / "0", "coxq", 0, "T1", 2.0, 1.0, 0.0, 1.0, 2.0)
    _task_run(tmp_path / "b" / "1", "coxq", 1, "T1", 2.0, 2.0, 0.0, 1.0, 2.0)
    bare.joinpath("metrics.csv").write_text("\n".join(
        line for line in bare.joinpath("metrics.csv").read_text().splitlines()
        if "budget" not in line) + "\n")
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.analysis"):
        fig = make_aggregate_figures(_groups(tmp_path / "b"))["aggregate_curves.png"]
    assert ("b/0: left out of the panel 'Cumulative collection cost / budget line' of "
            "aggregate_curves.png") in caplog.text
    assert caplog.text.count("b/0: left out") == 1
    assert [k for k in _lines(fig.axes[2]) if "task" in k] == ["coxq (1 task, n=1)"]
    assert [k for k in _lines(fig.axes[0]) if "task" in k] == ["coxq (1 task, n=2)"]
    with pytest.raises(ValueError, match=r"no 'algo.variant' in its config \(aggregate_curves"):
        make_aggregate_figures(_groups(tmp_path / "b"), method_key="algo.variant")
    with pytest.raises(ValueError, match="no run has the data of the panel 'Cumulative"):
        make_aggregate_figures(_groups(tmp_path / "b" / "0"))
    with pytest.raises(ValueError, match="no groups"):
        make_aggregate_figures([])


def _visible(fig) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def test_faceted_figures_one_panel_per_task_one_colour_per_method(tmp_path, caplog):
    pytest.importorskip("matplotlib")
    groups = _two_methods_two_tasks(tmp_path)  # labels "env.name=T1, algo.name=coxq", ...
    with caplog.at_level(logging.WARNING, logger="coxq_torchrl.analysis"):
        figs = make_figures(groups, facet_key="env.name")
    for fig in figs.values():
        assert [ax.get_title() for ax in _visible(fig)] == ["env.name=T1 (n=2 per line)",
                                                            "env.name=T2 (n=2 per line)"]
        assert "line: mean over seeds" in fig.get_suptitle()
    t1, t2 = _visible(figs["eval_return.png"])
    # eval returns at 1500: coxq 0, 10 (T1) and 100, 300 (T2); orac 5, 20 (T1); orac's T2
    # seeds end at 1500 and 2000 with one point each, so no common step: left out of T2
    assert _lines(t1) == {"algo.name=coxq (n=2)": ([1500.0], [5.0]),
                          "algo.name=orac (n=2)": ([1500.0], [12.5])}
    assert _lines(t2) == {"algo.name=coxq (n=2)": ([1500.0], [200.0])}
    assert "group env.name=T2, algo.name=orac: the seeds' step ranges" in caplog.text
    colour = {ax.get_title()[:11]: {ln.get_label(): ln.get_color() for ln in ax.get_lines()}
              for ax in (t1, t2)}
    t1_colour, t2_colour = colour["env.name=T1"], colour["env.name=T2"]
    assert t1_colour["algo.name=coxq (n=2)"] == t2_colour["algo.name=coxq (n=2)"]
    assert t1_colour["algo.name=coxq (n=2)"] != t1_colour["algo.name=orac (n=2)"]
    (legend,) = figs["eval_return.png"].legends  # one legend for the figure, none per panel
    assert [t.get_text() for t in legend.get_texts()] == ["algo.name=coxq", "algo.name=orac"]
    assert t1.get_legend() is None

    # each panel draws its own task's limit D (2 on T1, 4 on T2); the legend lists both
    t1, t2 = _visible(figs["eval_cost.png"])
    assert _lines(t1)["cost limit D = 2"][1] == [2.0, 2.0] and "cost limit D = 4" not in _lines(t1)
    assert _lines(t2)["cost limit D = 4"][1] == [4.0, 4.0]
    (legend,) = figs["eval_cost.png"].legends
    assert {"cost limit D = 2", "cost limit D = 4"} <= {t.get_text() for t in legend.get_texts()}

    # the budget line of each group, dashed in its method's colour
    t1, _ = _visible(figs["cumulative_cost.png"])
    budget = [ln for ln in t1.get_lines() if ln.get_label().startswith("budget")]
    assert sorted(ln.get_color() for ln in budget) == sorted(t1_colour.values())
    assert len(t1.get_lines()) == 4  # two methods' cumulative costs and their budgets
    assert {ln.get_linestyle() for ln in budget} == {"--"}
    for fig in figs.values():
        assert [ax.get_xscale() for ax in _visible(fig)] == ["linear", "linear"]


def test_faceted_panel_log_axis_one_axis_and_errors(tmp_path):
    pytest.importorskip("matplotlib")
    # T1: a method with ten times the frames puts that panel (only) on a log frame axis
    _two_methods_two_tasks(tmp_path)
    _task_run(tmp_path / "8", "cppo_pid", 0, "T1", 2.0, 7.0, 1.0, 3.0, 10.0, last=15000)
    groups = _groups(tmp_path)
    fig = make_figures(groups, facet_key="env.name")["eval_return.png"]
    t1, t2 = _visible(fig)
    assert (t1.get_xscale(), t2.get_xscale()) == ("log", "linear")
    assert t1.get_title() == "env.name=T1 (n=1-2 per line)"  # cppo_pid has one seed
    assert "log scale" in t1.get_xlabel() and "log" not in t2.get_xlabel()
    assert len(fig.axes) == 2  # two tasks: one row of two panels

    # a facet key every group shares: one axis, as without facets
    one = make_figures(groups, facet_key="env.horizon")["eval_return.png"]
    assert len(one.axes) == 1 and one.axes[0].get_legend() is not None
    with pytest.raises(ValueError, match=r"facet key 'algo.variant' is not a grouping key.*"
                                         r"group by it too"):
        make_figures(groups, facet_key="algo.variant")


def test_facets_grid_hides_spare_cells(tmp_path):
    pytest.importorskip("matplotlib")
    for i, task in enumerate(("T1", "T2", "T3", "T4")):
        _task_run(tmp_path / str(i), "coxq", 0, task, 2.0, 1.0, 0.0, 1.0, 2.0)
    fig = make_figures(_groups(tmp_path), facet_key="env.name")["eval_return.png"]
    assert len(fig.axes) == 6  # 2 rows x 3 columns
    assert [ax.get_title() for ax in _visible(fig)] == [
        f"env.name=T{i} (n=1 per line)" for i in range(1, 5)]
    # groups that differ in the facet key alone: one series, named "runs"
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["runs"]


def test_facet_series_come_from_the_label_keys_not_from_splitting_the_label(tmp_path):
    pytest.importorskip("matplotlib")
    from coxq_torchrl.analysis.cli import rename_groups

    # a facet value whose text has ", " in it (a dict as JSON)
    for i, (algo, kw) in enumerate([("coxq", {"a": 1, "b": 2}), ("orac", {"a": 1, "b": 2}),
                                    ("coxq", {"a": 3, "b": 4}), ("orac", {"a": 3, "b": 4})]):
        _task_run(tmp_path / str(i), algo, 0, "T1", 2.0, 1.0, 0.0, 1.0, 2.0, kwargs=kw)
    groups = _groups(tmp_path, group_by=["algo.name", "env.kwargs"])
    assert groups[0].label == 'algo.name=coxq, env.kwargs={"a": 1, "b": 2}'
    assert groups[0].label_keys == ("algo.name", "env.kwargs")

    def legend(gs):
        fig = make_figures(gs, facet_key="env.kwargs")["eval_return.png"]
        assert len(_visible(fig)) == 2
        return [t.get_text() for t in fig.legends[0].get_texts()]

    assert legend(groups) == ["algo.name=coxq", "algo.name=orac"]  # one colour per method
    # a name given with --name is a series of its own, kept whole
    rename_groups(groups, {groups[0].label: "COX-Q, seeds 0-4"})
    assert groups[0].label_keys == () and groups[2].label_keys == ("algo.name", "env.kwargs")
    assert legend(groups) == ["COX-Q, seeds 0-4", "algo.name=orac", "algo.name=coxq"]


def test_cli_facets_by_the_task_key_under_aggregate(tmp_path):
    from coxq_torchrl.analysis.cli import _facet_key, _parse

    groups = _two_methods_two_tasks(tmp_path)
    assert _facet_key(_parse(["r", "--aggregate"]), groups) == "env.name"
    assert _facet_key(_parse(["r", "--aggregate", "--task-key", "env.horizon"]),
                      groups) == "env.horizon"
    assert _facet_key(_parse(["r"]), groups) is None
    assert _facet_key(_parse(["r", "--aggregate", "--facet-by", ""]), groups) is None
    assert _facet_key(_parse(["r", "--facet-by", "algo.name"]), groups) == "algo.name"
    # grouped by method alone, an aggregate keeps one axis (env.name is no grouping key)
    by_algo = _groups(tmp_path, group_by=["algo.name"])
    assert _facet_key(_parse(["r", "--aggregate"]), by_algo) is None


def test_a_run_older_than_a_defaulted_key_groups_with_its_default(tmp_path):
    # optim.lr_cost_critic and replay.cost_priority did not exist when the first run was made:
    # it ran with what their defaults do, so it belongs with the run that states them.
    make_run(tmp_path / "old", SEED0, seed=0, optim={"lr_critic": 1e-3}, replay={"size": None})
    make_run(tmp_path / "new", SEED1, seed=1,
             optim={"lr_critic": 1e-3, "lr_cost_critic": None},
             replay={"size": None, "cost_priority": 1.0})
    make_run(tmp_path / "prio", SEED1, seed=0,
             optim={"lr_critic": 1e-3, "lr_cost_critic": None},
             replay={"size": None, "cost_priority": 8.0})
    groups = _groups(tmp_path)
    assert [(g.label, g.seeds) for g in groups] == [
        ("replay.cost_priority=1.0", [0, 1]), ("replay.cost_priority=8.0", [0])]
    assert load_run(tmp_path / "old").config["optim"]["lr_cost_critic"] is None
    # a config without the section gets nothing added
    assert "optim" not in load_run(make_run(tmp_path / "bare", SEED0)).config


def test_where_keeps_matching_runs_alternatives_per_key(tmp_path, capsys):
    from coxq_torchrl.analysis import select_runs

    for i, (algo, seed, hidden) in enumerate([("coxq", 0, [32, 32]), ("coxq", 1, [32, 32]),
                                              ("orac", 0, [32, 32]), ("sac_lag", 0, [64, 64])]):
        make_run(tmp_path / "runs" / str(i), SEED0, seed=seed, algo=algo)
        cfg_path = tmp_path / "runs" / str(i) / ".hydra" / "config.yaml"
        cfg = OmegaConf.load(cfg_path)
        cfg.algo.hidden = hidden
        OmegaConf.save(cfg, cfg_path)
    runs = [load_run(p) for p in find_runs([tmp_path / "runs"])]

    def kept(*where):
        return [r.path.name for r in select_runs(runs, list(where))]

    assert kept("algo.name=coxq") == ["0", "1"]
    assert kept("algo.name=coxq", "algo.name=sac_lag") == ["0", "1", "3"]  # one key: any
    assert kept("algo.name=coxq", "algo.name=orac", "seed=0") == ["0", "2"]  # two keys: all
    assert kept("algo.hidden=[64, 64]") == ["3"]  # non-strings as labels show them (JSON)
    assert kept("algo.name=a=b", "algo.name=orac") == ["2"]  # the value may hold "="
    with pytest.raises(ValueError, match=r"--where: key 'algo.nme' is in no run's config"):
        kept("algo.nme=coxq")
    with pytest.raises(ValueError, match=r"matches none of the 4 run\(s\); their values: "
                                         r"\{'algo.name': \['coxq', 'orac', 'sac_lag'\]\}"):
        kept("algo.name=tqc_lag")
    with pytest.raises(ValueError, match="--where takes KEY=VALUE"):
        kept("coxq")

    # the CLI: only the kept runs are grouped; a malformed condition fails before reading runs
    pytest.importorskip("matplotlib")
    out = tmp_path / "out"
    analysis.main([str(tmp_path / "runs"), "--out", str(out), "--dpi", "40",
                   "--group-by", "algo.name", "--where", "algo.name=coxq",
                   "--where", "algo.name=orac"])
    rows = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert [(r["group"], r["n_seeds"]) for r in rows] == [("algo.name=coxq", "2"),
                                                          ("algo.name=orac", "1")]
    with pytest.raises(SystemExit):
        analysis.main([str(tmp_path / "nope"), "--where", "=coxq"])
    assert "--where takes KEY=VALUE" in capsys.readouterr().err


def test_cli_names_groups(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    make_run(tmp_path / "runs" / "a", SEED0, seed=0, algo="coxq")
    make_run(tmp_path / "runs" / "b", SEED1, seed=0, algo="tqc_lag")
    out = tmp_path / "out"
    analysis.main([str(tmp_path / "runs"), "--out", str(out), "--dpi", "40",
                   "--name", "algo.name=coxq=COX-Q (ours)"])
    rows = list(csv.DictReader((out / "summary.csv").read_text().splitlines()))
    assert sorted(r["group"] for r in rows) == ["COX-Q (ours)", "algo.name=tqc_lag"]
    with pytest.raises(SystemExit, match=r"--name: no group is labelled \['algo.name=orac'\]; "
                                         r"the labels are \['algo.name=coxq'"):
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "algo.name=orac=x"])
    with pytest.raises(SystemExit, match=r"--name gives two groups the same name"):
        analysis.main([str(tmp_path / "runs"), "--out", str(out), "--name", "algo.name=coxq=x",
                       "--name", "algo.name=tqc_lag=x"])
    with pytest.raises(SystemExit):  # argparse: LABEL=NAME needed
        analysis.main([str(tmp_path / "runs"), "--name", "justaname"])
    assert "--name takes LABEL=NAME" in capsys.readouterr().err
