"""Atomic, verified checkpoints: a directory per checkpoint, a manifest written last.

Layout under ``<run_dir>/checkpoints/``::

    latest                   text file naming the newest complete checkpoint directory
    frames_<N>/state.pt      everything but the replay buffer (torch.save of tensors and
                             plain data only, see :mod:`~coxq_torchrl.checkpoints.plain_state`)
    frames_<N>/replay/       the replay buffer (TorchRL's ``ReplayBuffer.dumps``), if kept
    frames_<N>/manifest.json size and SHA-256 of every file above, written last

A checkpoint is written into a temporary directory, its manifest last, then renamed into
place; ``latest`` is replaced atomically afterwards, so an interrupted write leaves the
previous checkpoint in force. A write that fails (a full disk) removes its temporary
directory and raises :class:`CheckpointWriteError` naming the path; the checkpoints already on
disk stay. After a write, the newest ``keep`` checkpoints that pass :func:`verify_checkpoint`
(sizes and checksums) stay on disk; a damaged one is removed, never an intact one in its place.

Loading verifies every file against the manifest before reading it. A damaged checkpoint
(missing manifest, missing file, other size or checksum) is reported by path and the next
older one is used. Loading never writes into a checkpoint: the replay buffer is read from a
private copy, because TorchRL memory-maps its files and would extend (zero-fill) a truncated
one in place.

``state.pt`` is read with ``torch.load(..., weights_only=True)``: a file holding any other
object (whose unpickling could run code) is refused with :class:`UnsafeCheckpointError`, so
loading a policy or evaluating a run someone shared never runs code from it. Resuming also
reads the replay buffer through TorchRL, which unpickles its own metadata files
(``replay/``): resuming trusts the run directory.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import logging
import os
import pickle
import shutil
import tempfile
import zipfile
from collections.abc import Collection
from pathlib import Path
from typing import Any

import torch

from coxq_torchrl import _compat
from coxq_torchrl.checkpoints import plain_state

__all__ = [
    "CheckpointError",
    "CheckpointWriteError",
    "UnsafeCheckpointError",
    "checkpoint_dirs",
    "latest_checkpoint",
    "load_checkpoint_state",
    "load_replay",
    "save_checkpoint",
    "verify_checkpoint",
]

log = logging.getLogger(__name__)

MANIFEST = "manifest.json"
# A write error that leaves less free space than this on the checkpoint's file system is taken
# for a full disk: torch.save's zip writer reports a short write as "unexpected pos A vs B",
# without the errno.
FULL_DISK_BYTES = 1 << 20
_DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


class CheckpointError(RuntimeError):
    """No usable checkpoint: missing, or every candidate is damaged (each one is named)."""


class UnsafeCheckpointError(CheckpointError):
    """A ``state.pt`` holds objects other than tensors and plain data; it is not unpickled."""


class CheckpointWriteError(RuntimeError):
    """A checkpoint could not be written (e.g. no space left on device); the path is named.

    The partial checkpoint is removed; the ones written before stay in force.
    """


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

    ``state`` is stored as tensors and plain data (:func:`plain_state.encode`). The newest
    ``keep`` intact checkpoints (this one included) are kept; older ones, and damaged ones,
    are removed after the ``latest`` pointer moved.

    Raises:
        ValueError: ``keep`` is not an integer >= 1.
        TypeError: ``state`` holds a value that a checkpoint cannot store (named by path).
        CheckpointWriteError: the write failed (a full disk is said as such, with the path);
            the partial checkpoint is removed and the previous ones stay.
    """
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise ValueError(f"keep must be an integer >= 1, got {keep!r}.")
    encoded = plain_state.encode(state)  # before any write: an unstorable value fails first
    root = _root(run_dir)
    final = root / f"frames_{frames}"
    tmp = root / f".tmp_frames_{frames}"
    try:
        root.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        # TorchRL writes the replay buffer through memory maps, and a memory-mapped write that
        # finds the disk full kills the process (SIGBUS) instead of raising: check first.
        needed, free = _bytes_needed(encoded, replay), shutil.disk_usage(root).free
        if needed > free:
            raise OSError(errno.ENOSPC, f"{needed} bytes needed, {free} free", str(root))
        tmp.mkdir()
        torch.save(encoded, tmp / "state.pt")
        if replay is not None:
            replay.dumps(tmp / "replay")
        _write_manifest(tmp)
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        pointer_tmp = root / ".latest.tmp"
        pointer_tmp.write_text(final.name + "\n")
        os.replace(pointer_tmp, root / "latest")
    except (OSError, RuntimeError) as err:
        raise _write_error(err, root, tmp) from err
    _prune(root, final, keep)
    return final


def _bytes_needed(encoded: Any, replay) -> int:
    """About what a checkpoint takes on disk: its tensors' bytes and the replay storage's."""
    tensors: list[torch.Tensor] = []

    def walk(obj: Any) -> None:
        if isinstance(obj, torch.Tensor):
            tensors.append(obj)
        elif isinstance(obj, dict):
            for value in obj.values():
                walk(value)
        elif isinstance(obj, (list, tuple)):
            for value in obj:
                walk(value)

    walk(encoded)
    needed = sum(t.numel() * t.element_size() for t in tensors)
    if replay is not None and len(replay):
        needed += _compat.replay_inner_storage(replay).bytes()
    return needed


def _write_error(err: BaseException, root: Path, tmp: Path) -> CheckpointWriteError:
    """The clear error for a failed write, after removing the partial checkpoint."""
    full = isinstance(err, OSError) and err.errno in _DISK_FULL_ERRNOS
    if not isinstance(err, OSError):
        # torch's short-write RuntimeError ("unexpected pos A vs B") carries no errno: ask the
        # file system, before the partial files are removed (they hold what fitted).
        try:
            full = shutil.disk_usage(root).free < FULL_DISK_BYTES
        except OSError:
            full = False
    shutil.rmtree(tmp, ignore_errors=True)
    with contextlib.suppress(OSError):
        (root / ".latest.tmp").unlink(missing_ok=True)
    try:
        kept = f"; the last checkpoint stays {root / (root / 'latest').read_text().strip()}"
    except OSError:
        kept = "; no earlier checkpoint exists"
    name = tmp.name.removeprefix(".tmp_")
    if full:
        return CheckpointWriteError(
            f"no space left on device: cannot write checkpoint {name} under {root} ({err}); "
            f"removed the partial {tmp}{kept}. Free space there or set hydra.run.dir to a "
            f"larger disk, then resume."
        )
    return CheckpointWriteError(
        f"cannot write checkpoint {name} under {root}: {type(err).__name__}: {err}; removed "
        f"the partial {tmp}{kept}."
    )


def _prune(root: Path, final: Path, keep: int) -> None:
    """Keep ``final`` and the newest ``keep - 1`` older checkpoints that verify; remove the rest.

    Each kept one is checked against its manifest's checksums, not only sizes: a checkpoint a
    resumed run fell back past (one flipped byte) must be removed, not kept in place of an
    intact older one.
    """
    kept = 1
    for old in sorted(root.glob("frames_*"), key=_frames_of, reverse=True):
        if old == final:
            continue
        if kept < keep:
            problem = verify_checkpoint(old)
            if problem is None:
                kept += 1
                continue
            log.warning("removing damaged checkpoint %s: %s", old, problem)
        shutil.rmtree(old, ignore_errors=True)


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


def load_checkpoint_state(
    ckpt: str | Path, keys: Collection[str] | None = None
) -> dict[str, Any]:
    """The ``state.pt`` of a checkpoint directory (all its tensors on CPU), read-only.

    It is read with ``weights_only=True``: tensors and plain data only, so no code in the file
    runs. ``keys``: decode only these top-level entries (:func:`plain_state.decode`) and drop
    the rest, e.g. ``("actor", "config")`` for a policy, which then never builds the
    simulator state; the file is then memory-mapped, so the tensors of the other entries (the
    critics, the optimisers' moments) are never read from disk. ``None``: every entry.

    Raises:
        UnsafeCheckpointError: the file holds other objects (a checkpoint written by an older
            version, or a planted one); the message names the file and those objects.
        CheckpointError: the file cannot be read.
    """
    path = Path(ckpt) / "state.pt"
    # Memory-mapping needs torch.save's zip format; any other file goes to the plain loader,
    # whose refusal names what it holds.
    mmap = keys is not None and zipfile.is_zipfile(path)
    try:
        raw = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except pickle.UnpicklingError as err:
        raise _unsafe(path, err) from None
    except Exception as err:  # noqa: BLE001 - torch raises zip, pickle and EOF errors
        raise CheckpointError(f"cannot read {path}: {type(err).__name__}: {err}") from err
    if not isinstance(raw, dict):
        raise CheckpointError(f"{path} holds a {type(raw).__name__}, not a checkpoint's dict.")
    if keys is not None:
        raw = {k: v for k, v in raw.items() if k in keys}
    try:
        return plain_state.decode(raw)
    except (ValueError, TypeError, KeyError, RuntimeError) as err:
        raise CheckpointError(f"cannot read {path}: {err}") from err


def _unsafe(path: Path, err: Exception) -> CheckpointError:
    try:
        found = torch.serialization.get_unsafe_globals_in_checkpoint(path)
    except Exception:  # noqa: BLE001 - an unreadable file: the loader's own message says why
        found = []
    if not found:
        return CheckpointError(f"cannot read {path}: {type(err).__name__}: {err}")
    return UnsafeCheckpointError(
        f"{path} holds objects other than tensors and plain data ({', '.join(found)}); it is "
        f"not loaded, because unpickling them could run code from the file. Checkpoints "
        f"written by this version hold tensors and plain data only."
    )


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
