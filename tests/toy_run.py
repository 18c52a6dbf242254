"""The hydra config composed in-process, the toy task's few-second training run, and running a
trainer to its end: shared by the config, trainer, checkpoint and evaluation tests.

Hydra applies a later override of the same key over an earlier one, so a test extends
:data:`TOY_RUN`, :data:`CHECKPOINTED_RUN` or :data:`SMOKE_RUN` with its own ``key=value`` and
that value wins. conftest's ``checkpointed_run`` fixture is one trained
:data:`CHECKPOINTED_RUN`.
"""

import shutil
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf

from coxq_torchrl.configs import CONFIG_DIR as CONFIGS  # importing it stores the schema

# The toy task at a size that trains in seconds: 2 envs stepped 2 frames at a time, a 40-frame
# warm-up, 16x16 networks with 2 critics per signal, batches of 16, nothing logged to a backend
# and no progress bar. Each test adds the run length and the eval/log/checkpoint cadence.
TOY_RUN = [
    "env=ToyHazard-v0",
    "collector.warmup_frames=40",
    "collector.num_envs=2",
    "collector.frames_per_batch=2",
    "algo.hidden=[16,16]",
    "algo.num_qvalue_nets=2",
    "optim.batch_size=16",
    "progress_bar=false",
    "logger.backend=",
]

# 200 frames without evaluation, rows every 40 frames, checkpoints at 80, 160 and the final 200
# (the default keep=2 leaves 160 and 200).
CHECKPOINTED_RUN = [
    *TOY_RUN,
    "frames=200",
    "eval.every_frames=0",
    "logger.log_every_frames=40",
    "checkpoint.every_frames=80",
]

# Every algorithm's few-second run: :data:`TOY_RUN` over 240 frames, evaluations at 120 and 240
# (2 episodes each), rows every 40 frames, CSV logs, and only the final checkpoint.
SMOKE_RUN = [
    *TOY_RUN,
    "frames=240",
    "eval.every_frames=120",
    "eval.episodes=2",
    "logger.log_every_frames=40",
    "checkpoint.every_frames=0",
    "logger.backend=csv",
]


def compose_config(*overrides: str) -> DictConfig:
    """``coxq_torchrl/configs/config.yaml`` with ``overrides``, as ``train_coxq.py`` composes it."""
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        return compose("config", list(overrides))


def run_and_close(trainer):
    """Run ``trainer`` to its last frame and close it, also when the run raises; returns it (its
    ``history`` holds the logged rows)."""
    try:
        trainer.run()
    finally:
        trainer.close()
    return trainer


def copy_run(run_dir: Path, tmp_path: Path) -> Path:
    """A copy of ``run_dir`` at ``tmp_path / "copy"``: a test damages the copy, never a run
    that other tests read."""
    dst = tmp_path / "copy"
    shutil.copytree(run_dir, dst)
    return dst


def tiny(algo: str = "coxq", *extra: str) -> DictConfig:
    """The :data:`SMOKE_RUN` config of ``algo``, with ``extra`` overrides."""
    return compose_config(f"algo={algo}", *SMOKE_RUN, *extra)


def write_run(run_dir: Path, config: dict, metrics: dict[str, list[tuple[int, float]]]) -> Path:
    """A run dir as ``train_coxq.py`` leaves it for the analysis: ``config`` as the job's
    ``.hydra/config.yaml`` and ``metrics`` (name -> ``(frames, value)`` pairs) as the tidy
    ``metrics.csv``."""
    (run_dir / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(config), run_dir / ".hydra" / "config.yaml")
    rows = sorted((s, name, v) for name, series in metrics.items() for s, v in series)
    (run_dir / "metrics.csv").write_text(
        "frames,metric,value\n" + "".join(f"{s},{name},{v}\n" for s, name, v in rows))
    return run_dir
