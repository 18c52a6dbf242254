"""Multirun: every job's config is validated before the first job starts, and a job that
diverges fails without stopping the sweep's other jobs."""

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"
TINY = [
    "env=ToyHazard-v0", "frames=120", "collector.warmup_frames=40", "collector.num_envs=2",
    "collector.frames_per_batch=2", "eval.every_frames=0", "checkpoint.every_frames=0",
    "algo.hidden=[16,16]", "algo.num_qvalue_nets=2", "progress_bar=false", "logger.backend=",
]


def run(args, cwd, code=None):
    cmd = [sys.executable, str(SCRIPT), *args] if code is None else [sys.executable, "-c", code]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=240,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))


def test_bad_jobs_are_reported_before_any_job_starts(tmp_path):
    sweep = tmp_path / "sweep"
    proc = run(["-m", *TINY, "seed=0,1", "optim.batch_size=16,0,500,abc",
                f"hydra.sweep.dir={sweep}"], tmp_path)
    assert proc.returncode == 1
    err = proc.stderr
    assert "invalid config in 6 of 8 sweep jobs, none started" in err
    assert "job 1 (seed=0 optim.batch_size=0): config key 'optim.batch_size' must be an " \
           "integer >= 1, got 0" in err
    assert "job 2 (seed=0 optim.batch_size=500): optim.batch_size=500 > frames=120" in err
    # A value of the wrong type is refused by the typed schema while hydra composes the job.
    assert "job 3 (seed=0 optim.batch_size=abc): Error merging override optim.batch_size=abc: " \
           "Value 'abc' of type 'str' could not be converted to Integer" in err
    assert "job 5 (seed=1 optim.batch_size=0)" in err and "job 7 (seed=1" in err
    assert "Traceback" not in err
    assert not [p for p in sweep.glob("*") if p.is_dir()], "no job ran"


def test_a_diverged_job_does_not_stop_the_others(tmp_path):
    sweep = tmp_path / "sweep"
    args = ["-m", *TINY, "env.name=FaultyToy-v0", "optim.batch_size=16",
            "+env.kwargs.fault_step=30,100000", f"hydra.sweep.dir={sweep}"]
    code = (
        "import runpy, sys; sys.path.insert(0, {tests!r}); import faulty_envs; "
        "sys.argv = ['train_coxq.py', *{args!r}]; runpy.run_path({script!r}, run_name='__main__')"
    ).format(tests=str(REPO / "tests"), script=str(SCRIPT), args=args)
    proc = run([], tmp_path, code=code)
    assert proc.returncode == 1
    assert "training diverged: non-finite reward 'reward' (nan)" in \
        (sweep / "0" / "train_coxq.log").read_text()
    assert "finished 120 frames" in (sweep / "1" / "train_coxq.log").read_text()
