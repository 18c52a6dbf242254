"""Train COX-Q or a variant: ``python train_coxq.py [hydra overrides]``.

Also the ``train_coxq`` console script and ``python -m coxq_torchrl.train``, from any
directory: the configs ship in the package. Every knob is a key of
``coxq_torchrl/configs/config.yaml`` (and its groups ``env/``, ``algo/``,
``preset/``). Examples::

    python train_coxq.py                                  # COX-Q on SafetyHopperVelocity-v1
    python train_coxq.py env=ToyHazard-v0 frames=20000    # the fast toy CMDP
    python train_coxq.py algo=orac seed=1 collector.num_envs=8 collector.frames_per_batch=8
    python train_coxq.py algo=cppo_pid                    # the on-policy baseline (own loop)
    python train_coxq.py -m seed=0,1,2 algo=coxq,tqc_lag  # a sweep (hydra multirun)
    python train_coxq.py checkpoint.resume=outputs/2026-12-13/10-00-00   # continue a run

Outputs (logs, checkpoints) go to hydra's run directory, printed at the start. A resumed run
uses its own saved config (only safe keys such as ``frames`` may be overridden), keeps
writing into its own directory, and its recorded ``.hydra/config.yaml`` stays its own (with
the new ``frames``), also with ``hydra.run.dir`` set to the run dir. Keys set on the command
line or by the preset that the chosen algorithm does not read are listed in a warning.
Exit codes: 0 done (or already finished), 1 invalid config, unusable checkpoint, a checkpoint
that cannot be written (a full disk; the message names the path) or diverged training,
130/143 stopped by SIGINT/SIGTERM after saving.
"""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig

from coxq_torchrl.checkpoints.store import CheckpointError, CheckpointWriteError
from coxq_torchrl.configs import register_configs
from coxq_torchrl.configs.recorded_config import (
    RECORD,
    record_resumed_config,
    restore_recorded_configs,
)
from coxq_torchrl.configs.schema import check_override_names
from coxq_torchrl.configs.unused_keys import unused_settings_warning
from coxq_torchrl.trainers import ConfigError, Trainer
from coxq_torchrl.trainers.guards import TrainingDiverged
from coxq_torchrl.trainers.on_policy import make_trainer
from coxq_torchrl.trainers.signals import Interrupted

log = logging.getLogger("train_coxq")

register_configs()  # config.yaml extends the stored schema (coxq_torchrl/configs/schema.py)


def _summary(trainer: Trainer) -> None:
    s = trainer.summary()
    log.info("finished %d frames (%d updates) in %.0f s of wall time", s["frames"],
             s["updates"], s["wall_s"])
    log.info("%s", _evaluation_line(s))
    log.info("collection cost %.1f over %d episodes (budget line D x episodes = %.1f)",
             s["cumulative_cost"], s["episodes"], s["budget_cumulative"])
    log.info("run dir %s; final checkpoint %s", s["run_dir"], s["checkpoint"])


def _evaluation_line(s: dict) -> str:
    """The summary's evaluation line: which evaluation (and its frame), or that none ran."""
    if not s["evaluations"]:
        why = ("eval.every_frames=0" if not s["eval_every_frames"] else
               f"eval.every_frames={s['eval_every_frames']} > {s['frames']} frames")
        return f"no evaluation ran ({why}); evaluate the final checkpoint with coxq-eval"
    if s["eval_frame"] == s["frames"]:
        when = f"at the final frame {s['frames']}"
    else:
        when = f"at frame {s['eval_frame']}, {s['frames'] - s['eval_frame']} frames before the end"
    return (f"last evaluation ({when}): return {s['eval_return']:.3f}, cost "
            f"{s['eval_cost']:.3f} (limit D = {s['episode_cost_limit']:g} per episode)")


def _continue_log_in(run_dir: Path) -> None:
    """A resumed run's log lines go on in the run's own train_coxq.log too."""
    handler = logging.FileHandler(run_dir / "train_coxq.log")
    handler.setFormatter(logging.Formatter("[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"))
    logging.getLogger().addHandler(handler)


def main() -> None:
    """The command line: overrides of renamed keys are refused (with their new names) before
    hydra composes the config, then :func:`run` trains."""
    try:
        check_override_names(sys.argv[1:])
    except ConfigError as err:
        raise SystemExit(f"invalid config: {err}") from None
    run()


@hydra.main(config_path="configs", config_name="config", version_base="1.3")
def run(cfg: DictConfig) -> float:
    """Run one training job; returns the last evaluation return (for sweepers)."""
    hydra_cfg = HydraConfig.get()
    overrides = list(hydra_cfg.overrides.task)
    try:
        trainer = make_trainer(cfg, run_dir=hydra_cfg.runtime.output_dir, overrides=overrides)
    except ConfigError as err:
        restore_recorded_configs()  # a refused resume leaves the run's record as it was
        raise SystemExit(f"invalid config: {err}") from None
    except (CheckpointError, FileNotFoundError) as err:
        restore_recorded_configs()
        raise SystemExit(f"cannot resume: {err}") from None
    preset = hydra_cfg.runtime.choices.get("preset")
    unused = unused_settings_warning(trainer.cfg, overrides, preset)
    if unused:
        log.warning(unused)
    if trainer.resume_from is not None:
        # Hydra recorded this call's config (the defaults plus the overrides); the run's record
        # must describe what it trains: its own config, with the resume's overrides.
        subdir = hydra_cfg.output_subdir
        job_record = None if subdir is None else (
            Path(hydra_cfg.runtime.output_dir) / subdir / RECORD.name)
        record_resumed_config(trainer.cfg, overrides, trainer.run_dir, job_record)
        if trainer.run_dir.resolve() != Path(hydra_cfg.runtime.output_dir).resolve():
            _continue_log_in(trainer.run_dir)
        log.info("resuming run %s from %s (frame %d)", trainer.run_dir, trainer.resume_from,
                 trainer.frames)
    else:
        log.info("run dir %s", trainer.run_dir)
    if trainer.finished:
        trainer.close()
        log.info("run %s already finished at %d frames (frames=%d); nothing to do",
                 trainer.run_dir, trainer.frames, trainer.cfg["frames"])
        return trainer.last_eval.get("eval/return", math.nan)
    try:
        trainer.run()
    except TrainingDiverged as err:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            # An exception (not an exit) lets hydra record this job as failed, run the sweep's
            # other jobs, then fail the sweep.
            log.error("training diverged: %s", err)
            raise
        raise SystemExit(f"training diverged: {err}") from None
    except Interrupted as err:
        log.warning("%s; resume with: python train_coxq.py checkpoint.resume=%s", err,
                    trainer.run_dir)
        raise SystemExit(err.exit_code) from None
    except CheckpointWriteError as err:
        if hydra_cfg.mode == RunMode.MULTIRUN:
            log.error("%s", err)
            raise
        raise SystemExit(f"checkpoint not written: {err}") from None
    finally:
        trainer.close()
    _summary(trainer)
    return trainer.last_eval.get("eval/return", math.nan)


if __name__ == "__main__":
    main()
