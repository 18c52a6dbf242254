"""Resume from the run dir alone (its saved config, safe overrides only), logs that continue
in the same run dir, finished runs, and SIGINT/SIGTERM: save, say where, exit 130/143."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from toy_run import TOY_RUN, compose_config, run_and_close

from coxq_torchrl.analysis import load_run
from coxq_torchrl.checkpoints.store import latest_checkpoint
from coxq_torchrl.configs.resume import resume_config
from coxq_torchrl.trainers import ConfigError, Trainer

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"
TINY = [
    *TOY_RUN, "frames=120", "eval.every_frames=60", "eval.episodes=2",
    "logger.log_every_frames=20", "checkpoint.every_frames=0", "logger.backend=csv",
]


def script(args, tmp_path, timeout=180):
    return subprocess.run([sys.executable, str(SCRIPT), *args], cwd=tmp_path,
                          capture_output=True, text=True, timeout=timeout,
                          env=dict(os.environ, PYTHONPATH=str(REPO)))


def steps(run_dir: Path, metric: str) -> list[int]:
    csv = next(run_dir.glob(f"logs/*/scalars/{metric}.csv"))
    return [int(float(r.split(",")[0])) for r in csv.read_text().splitlines() if r]


def test_resume_from_the_run_dir_alone(tmp_path):
    run = tmp_path / "run"
    proc = script([*TINY, f"hydra.run.dir={run}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    assert f"run dir {run}" in out
    assert "final checkpoint" in out and str(run / "checkpoints" / "frames_120") in out
    # Only the run dir and a longer run: everything else comes from the saved config (a
    # fresh config would be the 1M-frame Hopper run).
    proc = script([f"checkpoint.resume={run}", "frames=200",
                   f"hydra.run.dir={tmp_path / 'call'}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    assert f"resuming run {run}" in out and "finished 200 frames" in out
    assert steps(run, "train/cumulative_cost") == list(range(20, 201, 20))
    assert steps(run, "eval/return") == [60, 120, 180]
    tidy = load_run(run)  # the resume call's own dir gets no metrics.csv: one run, one file
    assert tidy.series("train/cumulative_cost")[0].tolist() == list(range(20, 201, 20))
    assert not (tmp_path / "call" / "metrics.csv").exists()
    # The call's own record describes the run it continued, and so does the run's.
    assert _record(tmp_path / "call") == _record(run)
    assert (_record(run)["env"]["name"], _record(run)["frames"]) == ("ToyHazard-v0", 200)
    assert len(list(run.glob("logs/*"))) == 1, "one run, one log folder"
    assert "finished 200 frames" in (run / "train_coxq.log").read_text()
    assert latest_checkpoint(run).name == "frames_200"

    proc = script([f"checkpoint.resume={run}", f"hydra.run.dir={tmp_path / 'again'}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout + proc.stderr
    assert f"run {run} already finished at 200 frames (frames=200); nothing to do" in out
    assert "nan" not in out

    proc = script([f"checkpoint.resume={run}", "algo=orac", "optim.lr_actor=0.1",
                   f"hydra.run.dir={tmp_path / 'bad'}"], tmp_path)
    assert proc.returncode == 1
    assert "invalid config: checkpoint.resume: the run was trained with another config; " \
           "differing keys: algo.exploration.budget.enabled: checkpoint True, requested " \
           "False; algo.exploration.mode: checkpoint 'cox', requested 'optimistic'" \
           in proc.stderr
    assert "optim.lr_actor: checkpoint 0.0003, requested 0.1" in proc.stderr
    assert "Traceback" not in proc.stderr


def _record(run_dir: Path) -> dict:
    return OmegaConf.to_container(OmegaConf.load(run_dir / ".hydra" / "config.yaml"))


def test_resume_into_the_run_dir_keeps_the_runs_recorded_config(tmp_path):
    # Hydra writes the call's config (the Hopper defaults, frames=200) into
    # <hydra.run.dir>/.hydra/config.yaml before the run starts; with hydra.run.dir=R that is
    # the run's own record, which coxq-plot reads.
    run = tmp_path / "run"
    proc = script([*TINY, f"hydra.run.dir={run}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    before = _record(run)
    assert before["env"]["name"] == "ToyHazard-v0" and before["checkpoint"]["resume"] is None

    proc = script([f"checkpoint.resume={run}", "frames=200", f"hydra.run.dir={run}"], tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "finished 200 frames" in proc.stdout + proc.stderr
    after = _record(run)
    # The run's record, in its own shape (env.horizon null as hydra wrote it), with what the
    # resume changed: the longer run and the resume itself.
    assert after == {**before, "frames": 200,
                     "checkpoint": {**before["checkpoint"], "resume": str(run)}}
    assert load_run(run).config["env"]["name"] == "ToyHazard-v0"

    # A refused resume puts back the record hydra overwrote.
    proc = script([f"checkpoint.resume={run}", "frames=240", "algo=orac",
                   f"hydra.run.dir={run}"], tmp_path)
    assert proc.returncode == 1 and "invalid config: checkpoint.resume" in proc.stderr
    assert _record(run) == after


def test_resume_config_keeps_the_saved_config_and_takes_safe_keys():
    saved = {"frames": 100, "seed": 0, "env": {"name": "A", "kwargs": {"x": 1}},
             "logger": {"log_every_frames": 10}, "checkpoint": {"resume": None, "keep": 2}}
    requested = {"frames": 500, "seed": 3, "env": {"name": "B", "kwargs": {}},
                 "logger": {"log_every_frames": 50}, "checkpoint": {"resume": "r", "keep": 2}}
    out = resume_config(saved, requested, ["frames=500", "logger.log_every_frames=50",
                                           "checkpoint.resume=r"])
    assert out == {**saved, "frames": 500, "logger": {"log_every_frames": 50},
                   "checkpoint": {"resume": "r", "keep": 2}}
    with pytest.raises(ConfigError, match=r"differing keys: env.kwargs: checkpoint \{'x': 1\}, "
                                          r"requested \{\}; env.name: .*seed: checkpoint 0"):
        resume_config(saved, requested, None)
    with pytest.raises(ConfigError, match=r"the override 'preset=toy' cannot be applied"):
        resume_config(saved, requested, ["preset=toy"])


def _start(tmp_path, run):
    args = [*TINY, "frames=1000000", "checkpoint.every_frames=0", "eval.every_frames=0",
            f"hydra.run.dir={run}"]
    child = subprocess.Popen([sys.executable, str(SCRIPT), *args], cwd=tmp_path,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=dict(os.environ, PYTHONPATH=str(REPO)))
    csv = run / "logs"
    deadline = time.monotonic() + 120
    # Wait until training (not only the warm-up) runs: a loss has been logged.
    while time.monotonic() < deadline and child.poll() is None:
        if list(csv.glob("*/scalars/loss/qvalue.csv")):
            break
        time.sleep(0.1)
    assert child.poll() is None, child.communicate()[1][-3000:]
    return child


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_saves_and_exits_with_its_code(tmp_path, sig, code):
    run = tmp_path / "run"
    child = _start(tmp_path, run)
    child.send_signal(sig)
    out, err = child.communicate(timeout=60)
    assert child.returncode == code, err[-3000:]
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    ckpt = latest_checkpoint(run)
    frames = int(ckpt.name.split("_")[1])
    assert 40 < frames < 1_000_000
    assert f"stopped by {signal.Signals(sig).name}; checkpoint saved at {ckpt}" in out + err
    assert f"checkpoint.resume={run}" in out + err
    # The saved state resumes where it stopped.
    trainer = Trainer(compose_config(*TINY, f"checkpoint.resume={run}",
                                     f"frames={frames + 20}"), tmp_path / "unused")
    try:
        assert trainer.frames == frames
        trainer.run()
        assert trainer.frames == frames + 20
    finally:
        trainer.close()


def test_resume_from_code_of_a_checkpoint_saved_before_newer_keys(tmp_path):
    """A checkpoint whose config predates a key the schema has since gained (with a default)
    resumes from a config built in code: the missing key compares as its default."""
    import torch

    from coxq_torchrl.checkpoints.store import _write_manifest

    run = tmp_path / "run"
    run_and_close(Trainer(compose_config(*TINY, "frames=60"), run))
    ckpt = latest_checkpoint(run)
    state = torch.load(ckpt / "state.pt", weights_only=False)
    for key in ("precision", "cudagraphs"):  # as a checkpoint written before these existed
        del state["config"]["optim"][key]
    torch.save(state, ckpt / "state.pt")
    _write_manifest(ckpt)
    resumed = compose_config(*TINY, "frames=80", f"checkpoint.resume={run}")
    trainer = Trainer(resumed, tmp_path / "unused")
    try:
        assert trainer.frames == 60 and trainer.cfg["optim"]["precision"] == "fp32"
    finally:
        trainer.close()


def test_how_the_update_runs_may_change_on_resume():
    saved = {"optim": {"compile": False, "precision": "fp32", "cudagraphs": False, "lr_actor": 1},
             "checkpoint": {"resume": None}}
    requested = {"optim": {"compile": True, "precision": "bf16", "cudagraphs": False,
                           "lr_actor": 1}, "checkpoint": {"resume": "r"}}
    out = resume_config(saved, requested, ["optim.compile=true", "optim.precision=bf16"])
    assert out["optim"] == {"compile": True, "precision": "bf16", "cudagraphs": False,
                            "lr_actor": 1}


def test_a_checkpoint_saved_before_a_newer_rule_resumes_with_a_config_that_keeps_it(tmp_path):
    """The saved config is checked key by key; the rules between keys apply to the config the
    run resumes with, so a run made before a rule existed continues once that config keeps it."""
    import torch

    from coxq_torchrl.checkpoints.store import _write_manifest

    run = tmp_path / "run"
    run_and_close(Trainer(compose_config(*TINY, "frames=60"), run))
    ckpt = latest_checkpoint(run)
    state = torch.load(ckpt / "state.pt", weights_only=False)
    state["config"]["frames"] = 61  # not a whole number of batches of 2: refused today
    torch.save(state, ckpt / "state.pt")
    _write_manifest(ckpt)
    with pytest.raises(ConfigError, match=r"frames=61 is not a multiple of "
                                          r"collector.frames_per_batch=2"):
        Trainer(compose_config(*TINY, "frames=61", f"checkpoint.resume={run}"),
                tmp_path / "unused")
    trainer = Trainer(compose_config(*TINY, "frames=80", f"checkpoint.resume={run}"),
                      tmp_path / "unused")
    try:
        assert trainer.frames == 60 and trainer.cfg["frames"] == 80
    finally:
        trainer.close()
