"""Validate a run's config, or every job of a hydra multirun, before hydra starts any job.

Without this, a bad value in a sweep (``-m optim.batch_size=256,0``) is found only when its
job starts, possibly hours into the sweep. ``coxq_torchrl/configs/config.yaml`` registers
:class:`ValidateSweep` as a hydra callback: at ``on_multirun_start`` it expands the sweep the
way hydra's basic sweeper does, composes each job's config (hydra applies the typed schema
of :mod:`coxq_torchrl.configs.schema` while composing) and runs
:func:`~coxq_torchrl.configs.validation.validate_config` on it; if any job is invalid, the
sweep stops before launching anything, listing every bad job with its overrides and the error.

:class:`ValidateRun` does the same for a single run at ``on_run_start``, before hydra creates
the run directory (``outputs/<date>/<time>``): a rejected config leaves no directory behind.
"""

from __future__ import annotations

import logging
from typing import Any

from hydra.errors import HydraException
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from coxq_torchrl import _compat

__all__ = ["ValidateRun", "ValidateSweep", "sweep_jobs"]

log = logging.getLogger(__name__)


def sweep_jobs(task_overrides: list[str], config_loader) -> list[list[str]]:
    """The override list of each job of a sweep, in hydra's basic-sweeper order."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create(config_loader=config_loader).parse_overrides(task_overrides)
    return _compat.basic_sweeper_jobs(parsed)


def _reason(err: Exception) -> str:
    """The error of one job in one line; a composition error with the schema's reason."""
    if isinstance(err, HydraException) and err.__cause__ is not None:
        return f"{err}: {str(err.__cause__).splitlines()[0]}"
    return str(err)


def _validate_job(cfg: DictConfig) -> None:
    """Validate one composed job config (its ``hydra`` node left out).

    A resumed job is checked only key by key here: it is checked against its checkpoint's
    config when it starts.
    """
    from coxq_torchrl.configs.validation import validate_config

    with_hydra = OmegaConf.to_container(cfg, resolve=False)
    with_hydra.pop("hydra", None)
    plain = OmegaConf.to_container(OmegaConf.create(with_hydra), resolve=True)
    resuming = bool(plain.get("checkpoint", {}).get("resume"))
    validate_config(plain, whole=not resuming)


class ValidateRun(Callback):
    """Hydra callback: a single run's config is validated before its run directory exists."""

    def on_run_start(self, config: DictConfig, **kwargs: Any) -> None:
        from coxq_torchrl.configs.validation import ConfigError

        try:
            _validate_job(config)
        except ConfigError as err:
            # The message train_coxq prints for a config it rejects itself.
            raise SystemExit(f"invalid config: {err}") from None


class ValidateSweep(Callback):
    """Hydra callback: every job's config is validated before the multirun launches any."""

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        from hydra.core.global_hydra import GlobalHydra

        from coxq_torchrl.configs.validation import ConfigError

        loader = GlobalHydra.instance().config_loader()
        overrides = list(OmegaConf.to_container(config.hydra.overrides.task, resolve=False))
        jobs = sweep_jobs(overrides, loader)
        bad = []
        common = set.intersection(*(set(job) for job in jobs))
        for num, job in enumerate(jobs):
            try:
                _validate_job(loader.load_sweep_config(config, job))
            except (ConfigError, ValueError, HydraException) as err:
                swept = " ".join(o for o in job if o not in common)
                bad.append(f"job {num} ({swept}): {_reason(err)}")
        if bad:
            raise SystemExit(
                f"invalid config in {len(bad)} of {len(jobs)} sweep jobs, none started:\n  "
                + "\n  ".join(bad)
            )
        log.info("validated the configs of all %d sweep jobs", len(jobs))
