"""Kill a training run with SIGKILL after its first checkpoint, resume it, and compare its
metrics.csv with an uninterrupted run's: shared by the off- and on-policy trainer tests."""

import signal
import subprocess
import sys
import time
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "train_coxq.py"


def _scalars(run_dir: Path) -> dict[str, list[str]]:
    """metrics.csv's rows per metric (a resume cuts it back to the checkpoint's frame)."""
    out: dict[str, list[str]] = {}
    for line in Path(run_dir, "metrics.csv").read_text().splitlines()[1:]:
        name = line.split(",")[1]
        if not name.startswith("time/"):  # wall-clock timings differ between runs
            out.setdefault(name, []).append(line)
    return out


def assert_resume_after_sigkill_matches(args, tmp_path, run_script, *, frames, wait_s):
    """``args`` (a run of ``frames`` frames) uninterrupted, and killed + resumed: same rows."""
    full = tmp_path / "full"
    proc = run_script([*args, f"hydra.run.dir={full}"], cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]

    killed = tmp_path / "killed"
    child = subprocess.Popen(
        [sys.executable, str(SCRIPT), *args, f"hydra.run.dir={killed}"],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    pointer = killed / "checkpoints" / "latest"
    deadline = time.monotonic() + wait_s
    while not pointer.exists() and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait(timeout=30)
    assert pointer.exists(), "the run ended before writing a checkpoint"
    checkpoint_frames = int(pointer.read_text().strip().split("_")[1])
    assert checkpoint_frames < frames, "the kill must interrupt the run"

    proc = run_script(
        [*args, f"checkpoint.resume={killed}", f"hydra.run.dir={tmp_path / 'resume_call'}"],
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    expected, got = _scalars(full), _scalars(killed)
    assert expected.keys() == got.keys()
    for name in expected:
        assert got[name] == expected[name], f"{name} differs after resuming at {checkpoint_frames}"
