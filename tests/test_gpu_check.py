"""benchmarks/gpu_check.sh builds and runs every step on the CPU with --dry-run."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_gpu_check_dry_run_runs_every_step_on_the_cpu():
    env = {**os.environ, "PYTHON": sys.executable, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        ["bash", "benchmarks/gpu_check.sh", "--dry-run"], cwd=ROOT, env=env,
        capture_output=True, text=True, timeout=600,
    )
    out = proc.stdout
    assert proc.returncode == 0, out[-4000:] + proc.stderr[-4000:]
    assert "device=cpu dry_run=1" in out
    # The exploration benchmark's table and the training run's throughput line.
    assert "COXExploration cox" in out and "x plain" in out
    assert "num_envs=  4 utd=1" in out and "frames/s" in out and "updates/s" in out
    # The update benchmark runs, or says why it cannot on this checkout.
    assert "=== update benchmark: exit 0" in out or "update benchmark: SKIPPED" in out
    assert "gpu_check: all steps passed" in out


def test_gpu_check_rejects_unknown_arguments():
    proc = subprocess.run(["bash", "benchmarks/gpu_check.sh", "--fast"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "usage: bash benchmarks/gpu_check.sh [--dry-run] (got '--fast')" in proc.stderr
