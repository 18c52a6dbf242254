"""The progress bar's ETA uses the rate after the warm-up; the end-of-training summary."""

import io
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from toy_run import TOY_RUN, compose_config, run_and_close

from coxq_torchrl.train import _evaluation_line
from coxq_torchrl.trainers import Trainer
from coxq_torchrl.trainers import trainer as trainer_module
from coxq_torchrl.trainers.progress import NON_TTY_MININTERVAL_S, make_progress_bar, restart_rate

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


def test_off_a_terminal_the_bar_redraws_at_most_every_few_seconds():
    out = io.StringIO()  # not a tty, as a batch job's log file
    bar = make_progress_bar(1000, 0, enabled=True, file=out)
    clock = [0.0]
    bar._time = lambda: clock[0]
    bar.start_t = bar.last_print_t = 0.0
    for _ in range(1000):  # 1000 updates, 0.5 s apart: 500 s
        clock[0] += 0.5
        bar.update(1)
    bar.close()
    redraws = out.getvalue().count("frames/s")
    # One redraw every 5 s of the 500 s (plus the first and the closing one), not 1000.
    assert NON_TTY_MININTERVAL_S == 5.0
    assert 100 <= redraws <= 102, redraws


def test_trainer_restarts_the_rate_when_the_warmup_ends(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(trainer_module, "restart_rate", lambda bar: seen.append(bar.n))
    cfg = compose_config(*TOY_RUN, "progress_bar=true", "frames=80", "eval.every_frames=40",
                         "eval.episodes=2", "checkpoint.every_frames=0")
    trainer = run_and_close(Trainer(cfg, tmp_path))
    assert seen == [40]
    s = trainer.summary()
    assert s["frames"] == 80 and s["updates"] == 80 - 40 + 2
    assert math.isfinite(s["eval_return"]) and s["episode_cost_limit"] == 2.0
    assert s["evaluations"] == 2 and s["eval_frame"] == 80
    assert _evaluation_line(s).startswith("last evaluation (at the final frame 80): return ")
    assert s["budget_cumulative"] == 2.0 * s["episodes"]
    assert s["checkpoint"] == str(tmp_path / "checkpoints" / "frames_80")
    assert s["run_dir"] == str(tmp_path) and s["wall_s"] > 0


def _tiny_run(tmp_path, *extra):
    cfg = compose_config(*TOY_RUN, "eval.episodes=2", "checkpoint.every_frames=0", *extra)
    return run_and_close(Trainer(cfg, tmp_path)).summary()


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


def test_console_of_a_piped_run_keeps_log_lines_out_of_the_bar(tmp_path):
    # stdout and stderr into one pipe, unbuffered: what a console (or `2>&1 | tee`) shows.
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(REPO / "train_coxq.py"), "env=ToyHazard-v0", "frames=200",
         "collector.warmup_frames=40", "collector.num_envs=2", "collector.frames_per_batch=2",
         "eval.every_frames=0", "algo.hidden=[16,16]", "algo.num_qvalue_nets=2",
         "optim.batch_size=16", "logger.backend=", "logger.log_every_frames=40",
         "checkpoint.every_frames=0", "progress_bar=true", f"hydra.run.dir={tmp_path}"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=240,
        env=dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1"))
    wall = time.perf_counter() - start
    out = proc.stdout
    assert proc.returncode == 0, out[-3000:]
    # TorchRL's storage line starts a line of its own (tqdm cleared the bar before it), it is
    # not glued to the end of a bar redraw.
    [line] = [ln for ln in out.split("\n") if "Initialized LazyTensorStorage" in ln]
    assert "frames/s" not in line.split("\r")[-1], repr(line)
    assert line.split("\r")[-1].lstrip().startswith("\x1b[92m"), repr(line)
    # One rate: the bar's own frames/s, no second (window) fps field beside it.
    assert "fps=" not in out
    assert "ret=" in out  # the postfix is still shown, at the next redraw
    # Off a terminal the bar redraws every 5 s at most (plus its first and last draw).
    redraws = out.count("frames/s")
    assert redraws <= 3 + wall / NON_TTY_MININTERVAL_S, (redraws, wall)
