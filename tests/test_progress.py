"""The progress bar's ETA uses the rate after the warm-up; the end-of-training summary."""

import io
import math
from pathlib import Path

from hydra import compose, initialize_config_dir

from coxq_torchrl.train import _evaluation_line
from coxq_torchrl.trainers import Trainer
from coxq_torchrl.trainers import trainer as trainer_module
from coxq_torchrl.trainers.progress import make_progress_bar, restart_rate

REPO = Path(__file__).resolve().parents[1]


def test_restart_rate_forgets_the_warmup():
    bar = make_progress_bar(1000, 0, enabled=True, file=io.StringIO())
    bar.update(400)
    bar.start_t -= 100.0  # pretend the warm-up took 100 s
    restart_rate(bar)
    bar.update(10)
    d = bar.format_dict
    # tqdm's rate is (n - initial) / elapsed: 10 frames since the warm-up, not 410.
    assert d["initial"] == 400 and d["n"] == 410 and d["elapsed"] < 5
    bar.close()


def test_trainer_restarts_the_rate_when_the_warmup_ends(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(trainer_module, "restart_rate", lambda bar: seen.append(bar.n))
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        cfg = compose("config", [
            "env=ToyHazard-v0", "frames=80", "collector.warmup_frames=40",
            "collector.num_envs=2", "collector.frames_per_batch=2", "eval.every_frames=40",
            "eval.episodes=2", "algo.hidden=[16,16]", "algo.num_qvalue_nets=2",
            "optim.batch_size=16", "logger.backend=", "checkpoint.every_frames=0"])
    trainer = Trainer(cfg, tmp_path)
    try:
        trainer.run()
    finally:
        trainer.close()
    assert seen == [40]
    s = trainer.summary()
    assert s["frames"] == 80 and s["updates"] == 80 - 40 + 2
    assert math.isfinite(s["eval_return"]) and s["cost_limit"] == 2.0
    assert s["evaluations"] == 2 and s["eval_frame"] == 80
    assert _evaluation_line(s).startswith("last evaluation (at the final frame 80): return ")
    assert s["budget_cumulative"] == 2.0 * s["episodes"]
    assert s["checkpoint"] == str(tmp_path / "checkpoints" / "frames_80")
    assert s["run_dir"] == str(tmp_path) and s["wall_s"] > 0


def _tiny_run(tmp_path, *extra):
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        cfg = compose("config", [
            "env=ToyHazard-v0", "collector.warmup_frames=40", "collector.num_envs=2",
            "collector.frames_per_batch=2", "eval.episodes=2", "algo.hidden=[16,16]",
            "algo.num_qvalue_nets=2", "optim.batch_size=16", "logger.backend=",
            "checkpoint.every_frames=0", "progress_bar=false", *extra])
    trainer = Trainer(cfg, tmp_path)
    try:
        trainer.run()
    finally:
        trainer.close()
    return trainer.summary()


def test_summary_says_no_evaluation_ran_instead_of_nan(tmp_path):
    s = _tiny_run(tmp_path, "frames=60", "eval.every_frames=0")
    assert s["evaluations"] == 0 and s["eval_frame"] is None
    line = _evaluation_line(s)
    assert line == ("no evaluation ran (eval.every_frames=0); evaluate the final checkpoint "
                    "with coxq-eval")
    assert "nan" not in line


def test_summary_names_the_frame_of_an_older_evaluation(tmp_path):
    # Evaluations at frames 40 and 80; the run ends at 100, so the last one is 20 frames old.
    s = _tiny_run(tmp_path, "frames=100", "eval.every_frames=40")
    assert s["evaluations"] == 2 and s["eval_frame"] == 80 and s["frames"] == 100
    assert _evaluation_line(s).startswith(
        "last evaluation (at frame 80, 20 frames before the end): return ")


def test_summary_line_when_the_evaluation_cadence_exceeds_the_run():
    s = {"evaluations": 0, "eval_every_frames": 5000, "frames": 4000, "eval_frame": None}
    assert _evaluation_line(s).startswith(
        "no evaluation ran (eval.every_frames=5000 > 4000 frames)")
    resumed = {"evaluations": 3, "eval_frame": None, "frames": 900, "eval_return": 1.5,
               "eval_cost": 0.25, "cost_limit": 2.0}
    assert _evaluation_line(resumed) == (
        "last evaluation (at a frame the resumed checkpoint did not record): return 1.500, "
        "cost 0.250 (limit D = 2 per episode)")
