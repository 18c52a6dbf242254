"""The training loops (off-policy :class:`Trainer`, on-policy :class:`OnPolicyTrainer`), their
config validation, metrics and checkpoints (used by ``train_coxq``)."""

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
