"""The training loop, its config validation, metrics and checkpoints (used by train_coxq.py)."""

from coxq_torchrl.trainers.config import ConfigError, validate_config
from coxq_torchrl.trainers.metrics import METRICS, metrics_table_markdown
from coxq_torchrl.trainers.trainer import Trainer

__all__ = ["METRICS", "ConfigError", "Trainer", "metrics_table_markdown", "validate_config"]
