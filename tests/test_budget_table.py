"""benchmarks/budget_table.py: the variant labels its rows carry, read from each run's config."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from toy_run import compose_config

from coxq_torchrl.analysis.runs import Run

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table():
    spec = importlib.util.spec_from_file_location("budget_table",
                                                  REPO / "benchmarks" / "budget_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _run(*overrides: str) -> Run:
    cfg = compose_config("env=SpeedLimit1D-v0", "preset=speed_limit", *overrides)
    return Run(Path("run"), OmegaConf.to_container(cfg))


@pytest.mark.parametrize("overrides, label", [
    (["algo=coxq_shield"], "coxq_shield"),
    (["algo=coxq_shield", "algo.shield.threshold=2"], "coxq_shield(threshold=2)"),
    (["algo=coxq", "algo.shield.enabled=true", "algo.shield.threshold=1"],
     "coxq_shield(threshold=1)"),
    (["algo=coxq_ledger", "algo.shield.window=400"], "coxq_ledger(window=400)"),
    (["algo=coxq_shield", "algo.q_cost_limit=5.0"], "coxq_shield(q_cost_limit=5)"),
    (["algo=coxq_guard"], "coxq_guard"),
    (["algo=coxq_ledger", "algo.shield.rate_after_warmup=true"],
     "coxq_ledger(rate_after_warmup=true)"),
    (["algo=coxq_guard", "algo.shield.episode_threshold=null"],
     "coxq_guard(episode_threshold=null)"),
    (["algo=coxq_pid", "algo.cost_floor.ki=0"], "coxq_pid(ki=0)"),
    (["algo=tqc_lag", "algo.cost_floor.enabled=true"], "tqc_lag+floor"),
])
def test_a_run_is_labelled_by_what_its_config_changes(table, overrides, label):
    assert table.variant_label(_run(*overrides)) == label


def test_labels_split_on_commas_outside_parentheses(table):
    assert table.split_labels("coxq,coxq_shield(threshold=1,fallback=min_cost),,tqc_lag") == [
        "coxq", "coxq_shield(threshold=1,fallback=min_cost)", "tqc_lag"]
