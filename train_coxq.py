"""Train COX-Q or a variant: ``python train_coxq.py [hydra overrides]``.

Every knob is a key of ``configs/config.yaml`` (and its groups ``env/``, ``algo/``,
``preset/``). Examples::

    python train_coxq.py                                  # COX-Q on SafetyHopperVelocity-v1
    python train_coxq.py env=ToyHazard-v0 frames=20000    # the fast toy CMDP
    python train_coxq.py algo=orac seed=1 collector.num_envs=8 collector.frames_per_batch=8
    python train_coxq.py algo=cppo_pid                    # the on-policy baseline (own loop)
    python train_coxq.py -m seed=0,1,2 algo=coxq,tqc_lag  # a sweep (hydra multirun)
    python train_coxq.py checkpoint.resume=outputs/2026-12-13/10-00-00   # continue a run

Outputs (logs, checkpoints) go to hydra's run directory.
"""

from __future__ import annotations

import logging

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from coxq_torchrl.trainers import ConfigError
from coxq_torchrl.trainers.on_policy import make_trainer

log = logging.getLogger("train_coxq")


@hydra.main(config_path="configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    """Run one training job; returns the last evaluation return (for sweepers)."""
    try:
        trainer = make_trainer(cfg, run_dir=HydraConfig.get().runtime.output_dir)
    except ConfigError as err:
        raise SystemExit(f"invalid config: {err}") from None
    try:
        history = trainer.run()
    finally:
        trainer.close()
    evals = [row["eval/return"] for row in history if "eval/return" in row]
    final = evals[-1] if evals else float("nan")
    log.info("finished %d frames; last eval return %.3f; run dir %s",
             trainer.frames, final, trainer.run_dir)
    return final


if __name__ == "__main__":
    main()
