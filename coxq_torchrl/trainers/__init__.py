"""The training loops: off-policy :class:`Trainer` (COX-Q and its variants) and on-policy
:class:`OnPolicyTrainer` (CPPO-PID), what they build (:mod:`~.builders`), their update step
(:mod:`~.update_step`, :mod:`~.compile_options`), guards, signals, progress bar, metrics and
the checkpoint half of a trainer (:mod:`~.resumable`).

Config validation lives with the configs (:mod:`coxq_torchrl.configs.validation`; ``ConfigError``
and ``validate_config`` are re-exported here), checkpoint files in :mod:`coxq_torchrl.checkpoints`,
evaluation in :mod:`coxq_torchrl.evaluation`.
"""

from coxq_torchrl.configs.validation import ConfigError, validate_config
from coxq_torchrl.trainers.metrics import METRICS, metrics_table_markdown
from coxq_torchrl.trainers.on_policy import OnPolicyTrainer, make_trainer
from coxq_torchrl.trainers.trainer import Trainer

__all__ = [
    "METRICS",
    "ConfigError",
    "OnPolicyTrainer",
    "Trainer",
    "make_trainer",
    "metrics_table_markdown",
    "validate_config",
]
