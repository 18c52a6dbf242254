"""A resumed run's recorded config (``<run dir>/.hydra/config.yaml``) stays the run's own.

Hydra writes the job's composed config to ``<hydra.run.dir>/.hydra/config.yaml`` before the
task starts. For ``python train_coxq.py checkpoint.resume=R frames=N``, that config is the
command line's (the 1M-frame Hopper defaults plus ``frames=N``), not what the run trains: the
trainer continues R with R's saved config (:func:`~coxq_torchrl.configs.resume.resume_config`).
With ``hydra.run.dir=R`` the file hydra overwrites is R's own record, which ``coxq-plot``
reads to label and group the run; in a fresh job dir it would describe a run that never was.

So a resume keeps the record right:

* :class:`KeepRecordedConfig`, a hydra callback (registered in ``config.yaml``), reads R's
  record at ``on_run_start``, before hydra overwrites it;
* :func:`record_resumed_config`, once the trainer has accepted the resume, writes R's record
  with the overrides the resume applied (``frames`` and the other keys a resume may change) on
  top, to R and to the job's own dir;
* :func:`restore_recorded_configs`, when the resume is refused, puts back what hydra
  overwrote, so a refused resume leaves the run as it was.

The record keeps the shape hydra gave it (``env.horizon: null`` where the task's own is used,
the ``algo`` sections of other losses), so a resumed run groups with its sibling seeds.
"""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from coxq_torchrl.configs.resume import dotted_get, is_safe_on_resume, override_key

__all__ = [
    "KeepRecordedConfig",
    "RECORD",
    "record_resumed_config",
    "restore_recorded_configs",
]

log = logging.getLogger(__name__)

RECORD = Path(".hydra") / "config.yaml"  # where a run dir keeps its config (coxq-plot reads it)

# config.yaml files as they were before hydra wrote this job's config over them.
_before_run: dict[Path, str] = {}


class KeepRecordedConfig(Callback):
    """Hydra callback: before a resumed job starts, keep the config hydra is about to overwrite
    (the run's own record, when ``hydra.run.dir`` is the run dir)."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        if not OmegaConf.select(config, "checkpoint.resume"):
            return
        subdir = OmegaConf.select(config, "hydra.output_subdir")
        if subdir is None:  # hydra writes no config, so it overwrites none
            return
        path = Path(str(OmegaConf.select(config, "hydra.run.dir"))) / str(subdir) / "config.yaml"
        if path.is_file():
            _before_run[path.resolve()] = path.read_text(encoding="utf-8")


def restore_recorded_configs() -> list[Path]:
    """Put back every record hydra overwrote in this process; returns the paths restored."""
    restored = []
    for path, text in _before_run.items():
        if path.is_file() and path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
            restored.append(path)
    return restored


def _assign(tree: dict[str, Any], key: str, value: Any) -> None:
    """``tree[key] = value``; a mapping leaf by leaf, so the record keeps its other keys."""
    *parents, last = key.split(".")
    for part in parents:
        tree = tree.setdefault(part, {})
    if isinstance(value, Mapping) and isinstance(tree.get(last), dict):
        for sub, sub_value in value.items():
            _assign(tree[last], sub, sub_value)
    else:
        tree[last] = copy.deepcopy(value)


def _recorded_before(run_dir: Path, job_record: Path | None) -> dict[str, Any] | None:
    """The run's record as it was before this job: kept by :class:`KeepRecordedConfig`, or on
    disk where this job did not write it."""
    path = (run_dir / RECORD).resolve()
    if path in _before_run:
        text = _before_run[path]
    elif path.is_file() and (job_record is None or path != job_record.resolve()):
        text = path.read_text(encoding="utf-8")
    else:
        return None
    tree = OmegaConf.to_container(OmegaConf.create(text), resolve=False)
    return tree if isinstance(tree, dict) else None


def record_resumed_config(
    cfg: Mapping[str, Any],
    overrides: Sequence[str],
    run_dir: str | Path,
    job_record: str | Path | None,
) -> dict[str, Any]:
    """Write the resumed run's config where it is recorded; returns what was written.

    The record is the run's own (as it was before this job) with the command line's overrides
    of the keys a resume may change (:data:`~coxq_torchrl.configs.resume.SAFE_ON_RESUME`:
    ``frames``, ``checkpoint.resume``, ...) applied, their values taken from ``cfg``, the
    config the trainer resumes with; any other key given has the saved value already (a resume
    refuses another). A run without a record (trained in code) gets ``cfg`` itself.

    Args:
        cfg: the resumed trainer's config (``Trainer.cfg``).
        overrides: the command line's overrides (hydra's ``overrides.task``).
        run_dir: the run being resumed (``Trainer.run_dir``); its ``.hydra/config.yaml`` is
            written when the run has a ``.hydra`` dir.
        job_record: the ``config.yaml`` hydra wrote for this job (``None``: none written); it
            gets the same config.
    """
    run_dir = Path(run_dir)
    job = None if job_record is None else Path(job_record)
    recorded = _recorded_before(run_dir, job)
    if recorded is None:
        out = copy.deepcopy(dict(cfg))
    else:
        out = recorded
        for override in overrides:
            key = override_key(override)
            if not is_safe_on_resume(key):
                continue
            try:
                value = dotted_get(cfg, key)
            except (KeyError, TypeError):
                continue  # a key the resumed config does not have (resume_config refused it)
            _assign(out, key, value)
    targets = [run_dir / RECORD] if (run_dir / RECORD).parent.is_dir() else []
    if job is not None and all(job.resolve() != t.resolve() for t in targets):
        targets.append(job)
    for path in targets:
        path.parent.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(OmegaConf.create(out), path)
        log.info("recorded the resumed run's config in %s", path)
    return out
