"""Atomic checkpoints: a directory per checkpoint and a pointer file swapped with os.replace.

Layout under ``<run_dir>/checkpoints/``::

    latest            text file naming the newest complete checkpoint directory
    frames_<N>/state.pt   everything but the replay buffer (torch.save)
    frames_<N>/replay/    the replay buffer (TorchRL's ``ReplayBuffer.dumps``), if kept

A checkpoint directory is written completely before ``latest`` points to it, and the pointer
is replaced atomically, so an interrupted write leaves the previous checkpoint in force. Older
checkpoint directories are removed only after the pointer moved.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

import torch

__all__ = ["save_checkpoint", "latest_checkpoint", "load_checkpoint_state"]


def _root(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def save_checkpoint(run_dir: str | Path, frames: int, state: dict[str, Any], replay=None) -> Path:
    """Write ``state`` (and the replay buffer) as checkpoint ``frames_<frames>`` atomically."""
    root = _root(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"frames_{frames}"
    tmp = root / f".tmp_frames_{frames}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(state, tmp / "state.pt")
    if replay is not None:
        replay.dumps(tmp / "replay")
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    pointer_tmp = root / ".latest.tmp"
    pointer_tmp.write_text(final.name + "\n")
    os.replace(pointer_tmp, root / "latest")
    for old in root.glob("frames_*"):
        if old != final:
            shutil.rmtree(old, ignore_errors=True)
    return final


def latest_checkpoint(path: str | Path) -> Path:
    """The newest checkpoint directory of a run dir (or the given checkpoint dir itself)."""
    path = Path(path)
    if (path / "state.pt").is_file():
        return path
    pointer = _root(path) / "latest"
    if not pointer.is_file():
        raise FileNotFoundError(
            f"checkpoint.resume={str(path)!r}: no checkpoint found (expected "
            f"{pointer} or a checkpoint directory holding state.pt)."
        )
    ckpt = _root(path) / pointer.read_text().strip()
    if not (ckpt / "state.pt").is_file():
        raise FileNotFoundError(f"checkpoint pointer {pointer} names {ckpt}, which is incomplete.")
    return ckpt


def load_checkpoint_state(ckpt: Path) -> dict[str, Any]:
    """The ``state.pt`` of a checkpoint directory (all its tensors on CPU)."""
    return torch.load(ckpt / "state.pt", map_location="cpu", weights_only=False)
