"""What a trainer checkpoints and how a resumed run puts it back (exact resume).

:class:`ResumableTrainer` holds the :class:`~coxq_torchrl.trainers.Trainer` methods that turn
its state into a checkpoint and back: :meth:`~ResumableTrainer.state_dict` (networks, targets,
optimisers, α, λ, the env transforms' buffers, δ's budget included, counters, RNG states, the
simulator state and the collector's carried step), :meth:`~ResumableTrainer._load_learner_state`
and :meth:`~ResumableTrainer._load_collector_state`. Another family of algorithms overrides
``state_dict`` and ``_load_learner_state`` (:class:`~coxq_torchrl.trainers.OnPolicyTrainer`).
"""

from __future__ import annotations

import copy
import logging
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.envs.batched_envs import BatchedEnvBase

from coxq_torchrl import _compat
from coxq_torchrl.checkpoints.store import load_replay, save_checkpoint
from coxq_torchrl.envs.state import UnsupportedEnvState, get_env_state, set_env_state
from coxq_torchrl.policy import actor_entry
from coxq_torchrl.trainers import builders

__all__ = ["ResumableTrainer"]

log = logging.getLogger(__name__)


class ResumableTrainer:
    """The checkpoint half of :class:`~coxq_torchrl.trainers.Trainer` (a mixin: it reads the
    trainer's attributes)."""

    def state_dict(self, collector) -> dict[str, Any]:
        """Everything an exact resume needs, except the replay buffer (saved beside it)."""
        env_state, carrier = None, None
        base = self.train_env.base_env
        # The collector closes the env after its last batch; a closed batched env has no
        # copies left to read (the final checkpoint then resumes with fresh episodes).
        closed = isinstance(base, BatchedEnvBase) and base.is_closed
        if not self.cfg["collector"]["workers"] and not closed:
            try:
                env_state = get_env_state(self.train_env)
                carrier = _compat.collector_carrier(collector)
                carrier = None if carrier is None else carrier.clone()
            except UnsupportedEnvState as err:
                log.warning("checkpoint without env state (episodes restart on resume): %s", err)
        return {
            "frames": self.frames,
            "updates": self.updates,
            "evals": self.evals,
            "utd_carry": self.utd_carry,
            "replay_capacity": None if self.replay is None else self.replay.storage.max_size,
            "loss": self.loss.state_dict(),
            "cost_floor": None if self.cost_floor is None else self.cost_floor.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            # With collector workers too: δ's budget lives on this process's train env.
            "env_transform": self.train_env.transform.state_dict(),
            "env_state": env_state,
            "carrier": carrier,
            "metrics": self.metrics.state_dict(),
            "timers": dict(self.timers),
            "last_eval": dict(self.last_eval),
            "last_eval_frame": self.last_eval_frame,
            # The actor acts on normalised observations: load_policy applies the same map.
            "actor": actor_entry(
                self.actor,
                self.train_env.observation_spec["observation"].shape[-1],
                self.train_env.action_spec_unbatched,
                builders.observation_norm_stats(self.train_env),
            ),
            "rng": {
                "python": random.getstate(),
                "numpy": np.random.get_state(),
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            },
            "config": self.cfg,
        }

    def _replay_capacity(self) -> int:
        """``replay.size`` (default ``frames``); a resumed run keeps its checkpoint's."""
        size = self.cfg["replay"]["size"] or self.cfg["frames"]
        if self._resume_state is None:
            return size
        saved = self._resume_state["replay_capacity"]
        if self.cfg["replay"]["size"] not in (None, saved):
            raise ValueError(
                f"replay.size={self.cfg['replay']['size']} differs from the checkpoint's "
                f"buffer capacity {saved}; resume with replay.size=null or {saved}."
            )
        if size != saved:
            log.warning(
                "resumed run keeps the checkpoint's replay capacity %d (frames=%d)",
                saved, self.cfg["frames"],
            )
        return saved

    def _load_learner_state(self, state: dict[str, Any]) -> None:
        self.loss.load_state_dict(state["loss"])
        if self.cost_floor is not None and state.get("cost_floor") is not None:
            self.cost_floor.load_state_dict(state["cost_floor"])
            self.cost_floor.apply_(self.loss.lagrange)
        self._load_loop_state(state)
        self.utd_carry = state["utd_carry"]
        if not load_replay(self.replay, self.resume_from):
            log.warning("resuming without a saved replay buffer: the run will not be exact")

    def _load_loop_state(self, state: dict[str, Any]) -> None:
        """What every learner restores: optimisers, env transforms, counters, metrics, timers."""
        for name, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][name])
        # A copy: VecNormV2 adopts the loaded tensors and updates them in place.
        self.train_env.transform.load_state_dict(copy.deepcopy(state["env_transform"]))
        self.frames, self.updates = state["frames"], state["updates"]
        self.evals = state["evals"]
        self.metrics.load_state_dict(state["metrics"])
        self.timers.update(state["timers"])
        self.last_eval = dict(state["last_eval"])
        self.last_eval_frame = state["last_eval_frame"]

    def _load_collector_state(self, collector, state: dict[str, Any]) -> None:
        # After the collector's own reset: put the envs and the carried step back.
        if state["env_state"] is not None and state["carrier"] is not None:
            set_env_state(self.train_env, state["env_state"])
            _compat.set_collector_carrier(collector, state["carrier"])
            # The collector's reset went through the transforms (the observation statistics
            # count reset observations): put their checkpointed state back.
            self.train_env.transform.load_state_dict(copy.deepcopy(state["env_transform"]))
        rng = state["rng"]
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        torch.set_rng_state(rng["torch"])
        if rng["cuda"] is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(rng["cuda"])

    def _checkpoint(self, collector) -> Path:
        keep_replay = self.replay is not None and self.cfg["checkpoint"]["replay_buffer"]
        replay = self.replay if keep_replay else None
        self.last_checkpoint = save_checkpoint(
            self.run_dir, self.frames, self.state_dict(collector), replay,
            keep=self.cfg["checkpoint"]["keep"],
        )
        return self.last_checkpoint
