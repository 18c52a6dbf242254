"""The claims figures of coxq-plot (coxq_torchrl.analysis.claims_figures): episode_cost.png
and diagnostics.png on synthetic run dirs, their curves checked against hand-computed means."""

from __future__ import annotations

import numpy as np
import pytest
from test_analysis_claims import COXQ0, COXQ1, TQC, make_run

from coxq_torchrl.analysis import find_runs, group_runs, load_run, make_claims_figures


def _groups(path):
    return group_runs([load_run(p) for p in find_runs(path)], ["algo.name"])


def _line(ax, label):
    (line,) = [ln for ln in ax.lines if ln.get_label() == label]
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


@pytest.fixture
def sweep(tmp_path):
    make_run(tmp_path / "0", COXQ0, seed=0, algo="coxq")
    make_run(tmp_path / "1", COXQ1, seed=1, algo="coxq")
    make_run(tmp_path / "2", TQC[0], seed=0, algo="tqc_lag")
    return tmp_path


def test_episode_cost_figure_mean_limit_and_warmup(sweep):
    figs = make_claims_figures(_groups(sweep))
    assert list(figs) == ["episode_cost.png", "diagnostics.png"]
    full, zoom = figs["episode_cost.png"].axes
    assert zoom.get_ylim() == pytest.approx((-0.3, 6.0))                  # 3 D, D = 2
    ax = zoom
    # seeds 0 (100..500: 50 6 1 1 0) and 1 (200..500: 2 2 8 4) on the common range 200..500
    steps, mean = _line(ax, "algo.name=coxq (n=2)")
    assert steps.tolist() == [200, 300, 400, 500] and mean.tolist() == [4.0, 1.5, 4.5, 2.0]
    assert _line(ax, "algo.name=tqc_lag (n=1)")[1].tolist() == [1.0, 1.0, 1.0, 1.0]
    assert _line(ax, "cost limit D = 2")[1].tolist() == [2.0, 2.0]
    assert _line(ax, "end of warm-up (100 frames)")[0].tolist() == [100.0, 100.0]


def test_diagnostics_panels_skip_groups_without_the_metric(sweep):
    # tqc_lag logs the cap and MGDA fractions (as zeros) without COX exploration: left out
    axes = make_claims_figures(_groups(sweep))["diagnostics.png"].axes
    assert len(axes) == 6
    cap, mgda, delta, recent, interval, gap = axes
    for ax in (cap, mgda, delta, recent):
        assert not any("tqc_lag" in str(ln.get_label()) for ln in ax.lines)
    # cap: seed 0 0.4 0.2 0 0, seed 1 0.1 each, on 200..500
    assert _line(cap, "algo.name=coxq (n=2)")[1] == pytest.approx([0.25, 0.15, 0.05, 0.05])
    assert _line(mgda, "algo.name=coxq (n=2)")[1] == pytest.approx([0.1, 0.05, 0.0, 0.05])
    assert _line(delta, "algo.name=coxq (n=1)")[1].tolist() == [2.0, 1.0, 0.5, 0.5, 0.5]
    assert _line(recent, "algo.name=coxq: q_cost_cvar (n=1)")[1].tolist() == [0.5, 1, 2, 3]
    steps, values = _line(recent, "algo.name=coxq: recent_cost (n=1)")
    assert (steps.tolist(), values.tolist()) == ([100, 200, 300, 400, 500],
                                                 [0.0, 3.0, 3.0, 1.0, 1.5])
    assert _line(recent, "d = 2.5")[1].tolist() == [2.5, 2.5]
    assert "proxy of the\nrealised discounted cost" in recent.get_ylabel()
    # every group against the interval's cost per step / (1 - γ), 1 - γ = 0.1
    assert _line(interval, "algo.name=tqc_lag: q_cost_cvar (n=1)")[1].tolist() == [1, 1, 2, 2]
    assert _line(interval, "algo.name=tqc_lag: interval cost / (1 − γ) (n=1)")[1] == \
        pytest.approx([0.1, 0.2, 0.0, 0.1])
    # coxq: seed 0 pays 12 and 18 in 250 frames each, seed 1 10 in 500: common frame 500
    steps, values = _line(interval, "algo.name=coxq: interval cost / (1 − γ) (n=2)")
    assert steps.tolist() == [500] and values == pytest.approx([(0.72 + 0.2) / 2])
    assert "proxy\nof the realised discounted cost" in interval.get_ylabel()
    assert _line(gap, "algo.name=tqc_lag (n=1)")[1] == pytest.approx([0.9, 0.8, 2.0, 1.9])
    steps, values = _line(gap, "algo.name=coxq (n=1)")                  # seed 0 only: frame 500
    assert steps.tolist() == [500] and values == pytest.approx([3.0 - 0.72])


def test_no_diagnostics_without_cox_metrics_and_errors(tmp_path):
    make_run(tmp_path / "0", TQC[1], seed=1, algo="tqc_lag")  # no cox/ nor constraint/ metric
    assert list(make_claims_figures(_groups(tmp_path))) == ["episode_cost.png"]
    with pytest.raises(ValueError, match=r"unknown band 'iqr'"):
        make_claims_figures(_groups(tmp_path), band="iqr")
    with pytest.raises(ValueError, match=r"no groups to plot"):
        make_claims_figures([])
    make_run(tmp_path / "1", TQC[2], seed=2, algo="orac")
    orac = [g for g in _groups(tmp_path) if g.values["algo.name"] == "orac"]
    with pytest.raises(ValueError, match=r"no run has the metric 'train/episode_cost'"):
        make_claims_figures(orac)
