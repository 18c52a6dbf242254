"""The trainer's tidy <run dir>/metrics.csv (docs/METRICS.md): the writer, its truncation on
resume, and the file a real run writes, read back by coxq-plot's loader."""

import csv
from pathlib import Path

from omegaconf import OmegaConf
from toy_run import TOY_RUN, compose_config, run_and_close

from coxq_torchrl.analysis import load_run, read_metrics
from coxq_torchrl.analysis import runs as analysis_runs
from coxq_torchrl.trainers import Trainer
from coxq_torchrl.trainers.metrics_file import COLUMNS, FILE_NAME, MetricsFile

TINY = [
    *TOY_RUN, "frames=120", "eval.every_frames=60", "eval.episodes=2",
    "logger.log_every_frames=20", "checkpoint.every_frames=60",
]


def _cfg(*overrides):
    return compose_config(*TINY, *overrides)


def _train(cfg, run_dir):
    """Train in-process; the job config goes where hydra puts it, so coxq-plot can load it."""
    trainer = Trainer(cfg, run_dir)
    if not cfg.checkpoint.resume:
        (Path(run_dir) / ".hydra").mkdir(parents=True, exist_ok=True)
        OmegaConf.save(cfg, Path(run_dir) / ".hydra" / "config.yaml")
    return run_and_close(trainer).history


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_the_reader_and_the_writer_agree_on_the_format():
    assert analysis_runs.METRICS_FILE == FILE_NAME == "metrics.csv"
    assert tuple(analysis_runs.COLUMNS) == COLUMNS == ("frames", "metric", "value")


def test_append_skips_nan_and_keeps_full_precision(tmp_path):
    f = MetricsFile(tmp_path / "run" / "metrics.csv")
    f.append(20, {"eval/return": float("nan")})  # nothing to write: no file yet
    assert not f.path.exists()
    f.append(20, {"a": 0.1 + 0.2, "b": float("nan"), "c": 3})
    f.append(40, {"a": 1e-300})
    assert _rows(f.path) == [["frames", "metric", "value"], ["20", "a", "0.30000000000000004"],
                             ["20", "c", "3.0"], ["40", "a", "1e-300"]]
    tidy = read_metrics(f.path)
    assert tidy["value"].tolist() == [0.1 + 0.2, 1e-300, 3.0]  # sorted by metric, then frame


def test_truncate_keeps_rows_up_to_the_frame_and_drops_a_torn_line(tmp_path):
    f = MetricsFile(tmp_path / "metrics.csv")
    assert f.truncate(10) == 0 and not f.path.exists()
    for frames in (20, 40, 60):
        f.append(frames, {"x": frames / 10})
    with f.path.open("a") as fh:
        fh.write("80,x")  # a run killed mid-write
    assert f.truncate(40) == 2
    assert _rows(f.path) == [["frames", "metric", "value"], ["20", "x", "2.0"], ["40", "x", "4.0"]]
    f.append(60, {"x": 6.5})  # the resumed run logs frame 60 again, once
    assert [r[0] for r in _rows(f.path)[1:]] == ["20", "40", "60"]
    assert f.truncate(0) == 3 and _rows(f.path) == [["frames", "metric", "value"]]


def test_a_run_writes_its_history_to_metrics_csv_whatever_the_logger(tmp_path):
    run = tmp_path / "run"
    history = _train(_cfg("logger.backend="), run)  # no TorchRL logger at all
    assert not (run / "logs").exists()
    expected = sorted((row["frames"], k, v) for row in history for k, v in row.items()
                      if k != "frames")
    got = sorted((int(f), k, float(v)) for f, k, v in _rows(run / FILE_NAME)[1:])
    assert got == expected
    loaded = load_run(run)
    assert loaded.series("train/cumulative_cost")[0].tolist() == list(range(20, 121, 20))
    assert loaded.series("eval/return")[0].tolist() == [60, 120]


def test_resume_from_an_older_checkpoint_logs_each_frame_once(tmp_path):
    run = tmp_path / "run"
    first = _train(_cfg("logger.backend=csv"), run)
    before = _rows(run / FILE_NAME)
    # Continue from frames_60 as if the run had died after it: rows 80..120 are logged again.
    resumed = _train(_cfg("logger.backend=csv",
                          f"checkpoint.resume={run / 'checkpoints' / 'frames_60'}"),
                     tmp_path / "unused")
    assert resumed[0]["frames"] == 80
    rows = _rows(run / FILE_NAME)
    keys = [(r[0], r[1]) for r in rows[1:]]
    assert len(keys) == len(set(keys)), "a frame logged twice"
    assert len(rows) == len(before)
    steps = load_run(run).series("train/cumulative_cost")[0].tolist()
    assert steps == list(range(20, 121, 20))
    # the resumed rows replace the first run's (the same seed: the same cumulative cost)
    assert [r for r in rows if r[0] in ("20", "40", "60")] == [
        r for r in before if r[0] in ("20", "40", "60")]
    assert first[-1]["frames"] == resumed[-1]["frames"] == 120


def test_a_fresh_run_replaces_a_stale_metrics_csv(tmp_path):
    run = tmp_path / "run"
    MetricsFile(run / FILE_NAME).append(500, {"eval/return": 99.0})
    _train(_cfg("logger.backend=", "frames=60", "collector.warmup_frames=20",
                "eval.every_frames=0"), run)
    assert "99.0" not in (run / FILE_NAME).read_text()
    assert load_run(run).series("train/cumulative_cost")[0].tolist() == [20, 40, 60]

