"""Hydra multirun sweeps of train_coxq.py: the basic launcher, the joblib launcher and the
submitit launcher's local executor (docs/SWEEPS.md). Each sweep is two tiny toy runs in a
subprocess (~15 s; submitit starts one process per job)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from coxq_torchrl.analysis import load_run

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"
FRAMES = 240

# Two seeds of a few-second COX-Q run on the toy, logging CSV into each job's directory.
TINY_SWEEP = [
    "seed=0,1",
    "env=ToyHazard-v0",
    f"frames={FRAMES}",
    "collector.warmup_frames=40",
    "collector.num_envs=2",
    "collector.frames_per_batch=2",
    "eval.every_frames=120",
    "eval.episodes=2",
    "logger.log_every_frames=40",
    "checkpoint.every_frames=0",
    "algo.hidden=[16,16]",
    "algo.num_qvalue_nets=2",
    "optim.batch_size=16",
    "threads=1",
    "logger.backend=csv",
    "progress_bar=false",
]


def _sweep(sweep_dir: Path, *extra: str, base: list[str] = TINY_SWEEP,
           ok: bool = True) -> subprocess.CompletedProcess:
    env = dict(os.environ, HYDRA_FULL_ERROR="1")
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "-m", *base, *extra, f"hydra.sweep.dir={sweep_dir}"],
        cwd=sweep_dir.parent, capture_output=True, text=True, timeout=240, env=env,
    )
    if ok:
        assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _last_step(csv: Path) -> int:
    rows = [r for r in csv.read_text().splitlines() if r]
    assert rows, f"{csv} is empty"
    return int(float(rows[-1].split(",")[0]))


def _check_jobs(sweep_dir: Path) -> None:
    """Job dirs 0 and 1 (hydra.sweep.subdir = job number) with their config, log and CSVs."""
    assert (sweep_dir / "multirun.yaml").is_file()
    seeds = []
    for num in (0, 1):
        job = sweep_dir / str(num)
        cfg = OmegaConf.load(job / ".hydra" / "config.yaml")
        seeds.append(cfg.seed)
        assert f"finished {FRAMES} frames" in (job / "train_coxq.log").read_text()
        scalars = job / "logs" / f"coxq_ToyHazard-v0_seed{cfg.seed}" / "scalars"
        for name in ("eval/return.csv", "eval/cost.csv", "train/cumulative_cost.csv"):
            assert _last_step(scalars / name) == FRAMES, name
        tidy = load_run(job)  # the run's metrics.csv, as coxq-plot reads it
        assert tidy.series("eval/return")[0][-1] == FRAMES
    assert sorted(seeds) == [0, 1]


def test_seed_sweep_with_the_basic_launcher(tmp_path):
    sweep_dir = tmp_path / "sweep"
    proc = _sweep(sweep_dir)
    assert "Launching 2 jobs locally" in proc.stdout + proc.stderr
    _check_jobs(sweep_dir)


def test_seed_sweep_with_the_joblib_launcher(tmp_path):
    pytest.importorskip(
        "hydra_plugins.hydra_joblib_launcher",
        reason="hydra-joblib-launcher is not installed (pip install -e '.[sweep]')",
    )
    sweep_dir = tmp_path / "sweep"
    proc = _sweep(sweep_dir, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    assert "Joblib.Parallel(n_jobs=2" in proc.stdout + proc.stderr
    _check_jobs(sweep_dir)


def test_seed_sweep_through_submitit_local(tmp_path):
    # The launcher that submits a sweep to Slurm (hydra/launcher=submitit_slurm), with its local
    # executor: each job is pickled, run in its own process by submitit, and its result returned.
    pytest.importorskip(
        "hydra_plugins.hydra_submitit_launcher",
        reason="hydra-submitit-launcher is not installed (pip install -e '.[slurm]')",
    )
    sweep_dir = tmp_path / "sweep"
    proc = _sweep(sweep_dir, "hydra/launcher=submitit_local", "hydra.launcher.timeout_min=10")
    out = proc.stdout + proc.stderr
    # the sweep validation callback ran before submitit launched anything
    assert "validated the configs of all 2 sweep jobs" in out
    assert "Submitit 'local' sweep output dir" in out
    _check_jobs(sweep_dir)
    jobs = sorted(p for p in (sweep_dir / ".submitit").iterdir() if p.name.isdigit())
    assert len(jobs) == 2, "one submitit job per sweep job"
    for job in jobs:  # each ran in its own process and handed its result back
        assert (job / f"{job.name}_0_result.pkl").is_file()
        logs = "".join(p.read_text() for p in job.glob(f"{job.name}_0_log.*"))
        assert "Job completed successfully" in logs


def test_an_invalid_submitit_sweep_launches_nothing(tmp_path):
    pytest.importorskip("hydra_plugins.hydra_submitit_launcher")
    sweep_dir = tmp_path / "sweep"
    base = [o for o in TINY_SWEEP if not o.startswith("optim.batch_size=")]
    proc = _sweep(sweep_dir, "optim.batch_size=16,0", "hydra/launcher=submitit_local",
                  base=base, ok=False)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "invalid config in 2 of 4 sweep jobs, none started" in proc.stderr
    assert not (sweep_dir / ".submitit").exists() and not (sweep_dir / "0").exists()
