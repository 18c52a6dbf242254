"""The training loop's sections of the typed config schema: collection, optimisation, replay,
evaluation, logging and checkpoints (:class:`~coxq_torchrl.configs.schema.TrainConfig` holds
them next to the task's and the algorithm's sections).

Examples:
    >>> from omegaconf import OmegaConf
    >>> OmegaConf.structured(ReplayConfig).cost_priority  # a default: the YAML may omit it
    1.0
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from coxq_torchrl.configs.section import (
    ConfigError,
    Section,
    choice,
    int_or_null,
    integer,
    key,
    non_empty,
    number,
)

__all__ = [
    "CheckpointConfig",
    "CollectorConfig",
    "EvalConfig",
    "LoggerConfig",
    "OptimConfig",
    "ReplayConfig",
]


@dataclass
class CollectorConfig(Section):
    """``collector``: how transitions are collected (batched envs, worker processes).

    ``compile_policy`` (default false) may be omitted from the YAML.
    """

    PATH: ClassVar[str] = "collector"
    num_envs: int = key(integer(1))
    parallel_envs: bool = key()
    frames_per_batch: int = key(integer(1))
    workers: int = key(integer(0))
    warmup_frames: int = key(integer(0))
    compile_policy: bool = key(default=False)

    def relations(self) -> None:
        if self.frames_per_batch % self.num_envs:
            raise ConfigError(
                f"collector.frames_per_batch={self.frames_per_batch} must be a multiple of "
                f"collector.num_envs={self.num_envs} (each collection step yields one "
                f"transition per env)."
            )
        if self.workers and self.frames_per_batch % self.workers:
            raise ConfigError(
                f"collector.frames_per_batch={self.frames_per_batch} must be a multiple of "
                f"collector.workers={self.workers}."
            )


@dataclass
class OptimConfig(Section):
    """``optim``: update-to-data ratio, batch, learning rates, target rate and speed options.

    ``precision`` (``fp32`` | ``bf16``), ``cudagraphs`` and ``lr_cost_critic`` (null: the cost
    critics share ``lr_critic``) have defaults: the YAML may omit them.
    """

    PATH: ClassVar[str] = "optim"
    utd: float = key(number(0, lo_open=True))
    batch_size: int = key(integer(1))
    lr_actor: float = key(number(0, lo_open=True))
    lr_critic: float = key(number(0, lo_open=True))
    lr_cost_critic: float | None = key(number(0, lo_open=True, null=True), default=None)
    lr_alpha: float = key(number(0, lo_open=True))
    lr_lambda: float = key(number(0, lo_open=True))
    tau: float = key(number(0, 1, lo_open=True))
    policy_delay: int = key(integer(1))
    lambda_frozen_updates: int = key(integer(0))
    compile: bool = key()
    precision: str = key(choice("fp32", "bf16"), default="fp32")
    cudagraphs: bool = key(default=False)


@dataclass
class ReplayConfig(Section):
    """``replay``: the buffer's capacity (null = ``frames``), storage and sampling.

    ``cost_priority`` (default 1: uniform) may be omitted from the YAML.
    """

    PATH: ClassVar[str] = "replay"
    size: int | None = key(int_or_null)
    memmap: bool = key()
    cost_priority: float = key(number(0, lo_open=True), default=1.0)


@dataclass
class EvalConfig(Section):
    """``eval``: how often and how many deterministic episodes."""

    PATH: ClassVar[str] = "eval"
    every_frames: int = key(integer(0))
    episodes: int = key(integer(1))


@dataclass
class LoggerConfig(Section):
    """``logger``: backend (``""`` = none), cadence and names."""

    PATH: ClassVar[str] = "logger"
    backend: str = key(choice("csv", "tensorboard", "wandb", ""))
    log_every_frames: int = key(integer(1))
    project: str = key(non_empty)
    exp_name: str | None = key()


@dataclass
class CheckpointConfig(Section):
    """``checkpoint``: cadence, how many are kept, and the run to resume."""

    PATH: ClassVar[str] = "checkpoint"
    every_frames: int = key(integer(0))
    keep: int = key(integer(1))
    replay_buffer: bool = key()
    resume: str | None = key()
