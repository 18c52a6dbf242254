"""The authors' settings as the trainer runs them: δ frozen through the warm-up, the per-family
presets, observation normalisation (docs/ALGORITHM.md, "Presets")."""

import math
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from coxq_torchrl.trainers import Trainer

CONFIGS = Path(__file__).resolve().parents[1] / "configs"

TINY = [
    "env=ToyHazard-v0",
    "frames=120",
    "collector.warmup_frames=40",
    "collector.num_envs=2",
    "collector.frames_per_batch=2",
    "eval.every_frames=0",
    "logger.log_every_frames=10",
    "logger.backend=",
    "checkpoint.every_frames=0",
    "algo.hidden=[16,16]",
    "algo.num_qvalue_nets=2",
    "optim.batch_size=16",
    "progress_bar=false",
]


def compose_cfg(overrides=()):
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        return compose("config", list(overrides))


# ------------------------------------------------------------------------- δ in the warm-up
def test_delta_stays_at_init_through_the_warmup_and_moves_after(tmp_path):
    # Budget lr large enough that one step is visible; cost_limit 0 keeps c̄ - d away from 0.
    trainer = Trainer(compose_cfg([*TINY, "algo.exploration.budget.lr=1e-2"]), tmp_path)
    try:
        budget = trainer._budget
        assert budget.frozen and budget.unfreeze_after == 40
        history = trainer.run()
    finally:
        trainer.close()
    deltas = {row["frames"]: row["cox/delta"] for row in history if "cox/delta" in row}
    init = trainer.cfg["algo"]["exploration"]["budget"]["delta_init"]
    assert init == pytest.approx(math.e)
    assert [deltas[f] for f in (10, 20, 30, 40)] == [pytest.approx(init, abs=1e-12)] * 4
    assert all(abs(deltas[f] - init) > 1e-3 for f in (50, 60, 120))  # learning: δ adapts
    assert budget._adam_t.item() == 120 - 40  # one step per transition after the warm-up
