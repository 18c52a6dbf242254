"""Atomic, verified checkpoints: a directory per checkpoint, a manifest written last.

Layout under ``<run_dir>/checkpoints/``::

    latest                   text file naming the newest complete checkpoint directory
    frames_<N>/state.pt      everything but the replay buffer (torch.save)
    frames_<N>/replay/       the replay buffer (TorchRL's ``ReplayBuffer.dumps``), if kept
    frames_<N>/manifest.json size and SHA-256 of every file above, written last

A checkpoint is written into a temporary directory, its manifest last, then renamed into
place; ``latest`` is replaced atomically afterwards, so an interrupted write leaves the
previous checkpoint in force. The newest ``keep`` intact checkpoints stay on disk.

Loading verifies every file against the manifest before reading it. A damaged checkpoint
(missing manifest, missing file, other size or checksum) is reported by path and the next
older one is used. Loading never writes into a checkpoint: the replay buffer is read from a
private copy, because TorchRL memory-maps its files and would extend (zero-fill) a truncated
one in place.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from coxq_torchrl import _compat

__all__ = [
    "CheckpointError",
    "checkpoint_dirs",
    "latest_checkpoint",
    "load_checkpoint_state",
    "load_replay",
    "save_checkpoint",
    "verify_checkpoint",
]

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"


class CheckpointError(RuntimeError):
    """No usable checkpoint: missing, or every candidate is damaged (each one is named)."""


def _root(run_dir: str | Path) -> Path:
    return Path(run_dir) / "checkpoints"


def _frames_of(ckpt: Path) -> int:
    try:
        return int(ckpt.name.split("_", 1)[1])
    except (IndexError, ValueError):
        return -1


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _files(ckpt: Path) -> list[Path]:
    return sorted(p for p in ckpt.rglob("*") if p.is_file() and p.name != MANIFEST)


def _write_manifest(ckpt: Path) -> None:
    files = {
        str(p.relative_to(ckpt)): {"size": p.stat().st_size, "sha256": _sha256(p)}
        for p in _files(ckpt)
    }
    tmp = ckpt / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps({"files": files}, indent=1))
    os.replace(tmp, ckpt / MANIFEST)


def verify_checkpoint(ckpt: str | Path) -> str | None:
    """What is wrong with checkpoint directory ``ckpt``, or ``None`` when it is intact.

    Examples:
        >>> verify_checkpoint("/nonexistent/frames_10")
        'no manifest.json (the checkpoint was not completely written)'
    """
    ckpt = Path(ckpt)
    manifest = ckpt / MANIFEST
    if not manifest.is_file():
        return f"no {MANIFEST} (the checkpoint was not completely written)"
    try:
        files = json.loads(manifest.read_text())["files"]
    except (ValueError, KeyError, TypeError) as err:
        return f"{MANIFEST} is unreadable ({err})"
    if "state.pt" not in files:
        return f"{MANIFEST} lists no state.pt"
    for rel, expected in files.items():
        path = ckpt / rel
        if not path.is_file():
            return f"{rel} is missing"
        size = path.stat().st_size
        if size != expected["size"]:
            return f"{rel} has {size} bytes, the manifest says {expected['size']}"
        if _sha256(path) != expected["sha256"]:
            return f"{rel} does not match its checksum"
    extra = {str(p.relative_to(ckpt)) for p in _files(ckpt)} - set(files)
    if extra:
        return f"files not in the manifest: {sorted(extra)}"
    return None


def save_checkpoint(
    run_dir: str | Path, frames: int, state: dict[str, Any], replay=None, keep: int = 2
) -> Path:
    """Write ``state`` (and the replay buffer) as checkpoint ``frames_<frames>`` atomically.

    The newest ``keep`` checkpoints (this one included) are kept; older ones are removed
    after the ``latest`` pointer moved.
    """
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ValueError(f"keep must be an integer >= 1, got {keep!r}.")
    root = _root(run_dir)
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"frames_{frames}"
    tmp = root / f".tmp_frames_{frames}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    torch.save(state, tmp / "state.pt")
    if replay is not None:
        replay.dumps(tmp / "replay")
    _write_manifest(tmp)
    shutil.rmtree(final, ignore_errors=True)
    os.replace(tmp, final)
    pointer_tmp = root / ".latest.tmp"
    pointer_tmp.write_text(final.name + "\n")
    os.replace(pointer_tmp, root / "latest")
    # Keep the newest `keep` that look intact; a damaged one (a resumed run fell back past
    # it) is never kept in place of an intact older one.
    kept = 1
    for old in sorted(root.glob("frames_*"), key=_frames_of, reverse=True):
        if old == final:
            continue
        if kept < keep and _sizes_match(old):
            kept += 1
        else:
            shutil.rmtree(old, ignore_errors=True)
    return final


def _sizes_match(ckpt: Path) -> bool:
    """Cheap intactness check (manifest present, every file of the listed size)."""
    try:
        files = json.loads((ckpt / MANIFEST).read_text())["files"]
        return all((ckpt / rel).stat().st_size == meta["size"] for rel, meta in files.items())
    except (OSError, ValueError, KeyError, TypeError):
        return False


def checkpoint_dirs(run_dir: str | Path) -> list[Path]:
    """A run's checkpoint directories, the one ``latest`` names first, then newest first."""
    root = _root(run_dir)
    ckpts = sorted(root.glob("frames_*"), key=_frames_of, reverse=True)
    pointer = root / "latest"
    if pointer.is_file():
        named = root / pointer.read_text().strip()
        if named in ckpts:
            ckpts.remove(named)
            ckpts.insert(0, named)
    return [c for c in ckpts if c.is_dir()]


def latest_checkpoint(path: str | Path) -> Path:
    """The newest intact checkpoint of a run dir (or the given checkpoint dir itself).

    Damaged checkpoints are logged by path, with what is wrong, and skipped.

    Raises:
        FileNotFoundError: no checkpoint at all under ``path``.
        CheckpointError: every checkpoint found is damaged (the message names each one).
    """
    path = Path(path)
    if (path / "state.pt").is_file() or (path / MANIFEST).is_file():
        candidates = [path]
    else:
        candidates = checkpoint_dirs(path)
        if not candidates:
            raise FileNotFoundError(
                f"no checkpoint found in {path} (expected {_root(path) / 'latest'} or a "
                f"checkpoint directory holding state.pt)."
            )
    problems = []
    for ckpt in candidates:
        problem = verify_checkpoint(ckpt)
        if problem is None:
            if problems:
                log.warning("using the older checkpoint %s", ckpt)
            return ckpt
        log.error("damaged checkpoint %s: %s", ckpt, problem)
        problems.append(f"{ckpt}: {problem}")
    raise CheckpointError("no intact checkpoint; damaged: " + "; ".join(problems))


def load_checkpoint_state(ckpt: str | Path) -> dict[str, Any]:
    """The ``state.pt`` of a checkpoint directory (all its tensors on CPU), read-only."""
    path = Path(ckpt) / "state.pt"
    try:
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # noqa: BLE001 - torch raises zip, pickle and EOF errors
        raise CheckpointError(f"cannot read {path}: {type(err).__name__}: {err}") from err


def load_replay(replay, ckpt: str | Path) -> bool:
    """Fill ``replay`` from the checkpoint's ``replay/`` copy; ``False`` when there is none.

    The files are copied to a temporary directory first, so the checkpoint is never written.
    """
    src = Path(ckpt) / "replay"
    if not src.is_dir():
        return False
    with tempfile.TemporaryDirectory(prefix="coxq_replay_") as tmp:
        copy = Path(tmp) / "replay"
        shutil.copytree(src, copy)
        replay.loads(copy)
        storage = _compat.replay_inner_storage(replay)
        # A storage that still maps the temporary files would lose them below.
        if hasattr(storage, "is_memmap") and storage.is_memmap():
            saved = getattr(storage, "saved_path", None)
            if saved is not None and Path(saved).is_relative_to(tmp):
                _compat.set_replay_inner_storage(replay, storage.clone())
    return True
