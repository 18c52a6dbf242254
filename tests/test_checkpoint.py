"""Damaged checkpoints: a manifest with sizes and checksums, verified on load; a damaged
checkpoint is named and the previous one used; loading never writes; the newest
``checkpoint.keep`` are kept; a final checkpoint is written when training ends."""

import hashlib
import json
from functools import partial
from pathlib import Path

import pytest
from toy_run import CHECKPOINTED_RUN, compose_config, copy_run, run_and_close

from coxq_torchrl.checkpoints.store import (
    CheckpointError,
    latest_checkpoint,
    load_checkpoint_state,
    verify_checkpoint,
)
from coxq_torchrl.trainers import ConfigError, Trainer

cfg = partial(compose_config, *CHECKPOINTED_RUN)


def digest(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def test_final_checkpoint_and_keep(checkpointed_run):
    run = checkpointed_run
    ckpts = sorted(p.name for p in (run / "checkpoints").glob("frames_*"))
    assert ckpts == ["frames_160", "frames_200"]
    assert (run / "checkpoints" / "latest").read_text().strip() == "frames_200"
    manifest = json.loads((run / "checkpoints" / "frames_200" / "manifest.json").read_text())
    assert "state.pt" in manifest["files"]
    assert any(k.startswith("replay/") for k in manifest["files"])
    assert verify_checkpoint(run / "checkpoints" / "frames_200") is None
    state = load_checkpoint_state(run / "checkpoints" / "frames_200")
    assert state["frames"] == 200 and "actor" in state


def test_keep_one(tmp_path):
    run_and_close(Trainer(cfg("checkpoint.keep=1"), tmp_path))
    assert [p.name for p in (tmp_path / "checkpoints").glob("frames_*")] == ["frames_200"]


def test_checkpoint_keep_is_validated():
    from coxq_torchrl.trainers import validate_config

    with pytest.raises(ConfigError, match=r"'checkpoint.keep' must be an integer >= 1, got 0"):
        validate_config(cfg("checkpoint.keep=0"))


def _truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 20])


def test_truncated_replay_file_falls_back_to_the_previous_checkpoint(checkpointed_run, tmp_path,
                                                                    caplog):
    run = copy_run(checkpointed_run, tmp_path)
    newest = run / "checkpoints" / "frames_200"
    replay_file = max((newest / "replay").rglob("*.memmap"), key=lambda p: p.stat().st_size)
    _truncate(replay_file)
    before = digest(run / "checkpoints")
    with caplog.at_level("ERROR"):
        ckpt = latest_checkpoint(run)
    assert ckpt == run / "checkpoints" / "frames_160"
    rel = replay_file.relative_to(newest)
    assert f"damaged checkpoint {newest}: {rel} has" in caplog.text
    resumed = Trainer(cfg(f"checkpoint.resume={run}", "frames=240"), tmp_path / "unused")
    try:
        assert resumed.frames == 160 and len(resumed.replay) == 160
        obs = resumed.replay.storage[:160]["observation"]
        assert (obs.abs().sum(-1) > 0).all(), "no stored observation was zero-filled"
    finally:
        resumed.close()
    assert digest(run / "checkpoints") == before, "loading wrote into the checkpoints"


def test_training_on_after_a_fallback_keeps_intact_checkpoints(checkpointed_run, tmp_path):
    run = copy_run(checkpointed_run, tmp_path)
    _truncate(run / "checkpoints" / "frames_200" / "state.pt")
    resumed = Trainer(cfg(f"checkpoint.resume={run}", "frames=240"), tmp_path / "unused")
    try:
        assert resumed.frames == 160
        resumed.run()
    finally:
        resumed.close()
    # The damaged frames_200 does not take the place of the intact frames_160.
    kept = sorted(p.name for p in (run / "checkpoints").glob("frames_*"))
    assert kept == ["frames_160", "frames_240"]
    assert all(verify_checkpoint(run / "checkpoints" / k) is None for k in kept)


def test_truncated_state_is_named_by_path(checkpointed_run, tmp_path, caplog):
    run = copy_run(checkpointed_run, tmp_path)
    for name in ("frames_160", "frames_200"):
        _truncate(run / "checkpoints" / name / "state.pt")
    with pytest.raises(CheckpointError, match=r"no intact checkpoint; damaged: .*frames_200: "
                                              r"state.pt has \d+ bytes, the manifest says"):
        latest_checkpoint(run)


def test_checkpoint_without_manifest_is_damaged(checkpointed_run, tmp_path):
    run = copy_run(checkpointed_run, tmp_path)
    (run / "checkpoints" / "frames_200" / "manifest.json").unlink()
    assert latest_checkpoint(run) == run / "checkpoints" / "frames_160"


def test_flipped_byte_is_caught_by_the_checksum(checkpointed_run, tmp_path):
    run = copy_run(checkpointed_run, tmp_path)
    state = run / "checkpoints" / "frames_200" / "state.pt"
    data = bytearray(state.read_bytes())
    data[len(data) // 2] ^= 0xFF
    state.write_bytes(bytes(data))
    assert verify_checkpoint(state.parent) == "state.pt does not match its checksum"


def test_loading_never_writes(checkpointed_run, tmp_path):
    run = copy_run(checkpointed_run, tmp_path)
    before = digest(run / "checkpoints")
    resumed = Trainer(cfg(f"checkpoint.resume={run}", "frames=220"), tmp_path / "unused")
    try:
        assert resumed.frames == 200
    finally:
        resumed.close()
    assert digest(run / "checkpoints") == before
