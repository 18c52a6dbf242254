"""The on-policy training loop (CPPO-PID): roll out, update λ, PPO epochs, evaluate, log,
checkpoint.

One iteration: TorchRL's ``Collector`` yields a rollout of ``collector.frames_per_batch``
transitions from the current policy; the PID controller updates λ from the mean cost of the
last ``algo.pid.cost_window`` training episodes; GAE runs on reward and cost; then up to
``algo.ppo.epochs`` passes over shuffled minibatches of ``optim.batch_size``, stopped early once
the KL divergence from the rollout policy exceeds ``algo.ppo.target_kl`` (OmniSafe's PPO).

Metrics, evaluation, checkpoints and logs are the off-policy trainer's (same names, same
layout). Checkpoints are written between iterations, when the rollout has been consumed: the
rollout buffer is never part of the state, and with the env state and the collector's carried
step saved, a resumed run continues the interrupted episodes and collects the same next rollout.
"""

from __future__ import annotations

import collections
import logging
import math
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.modules import IndependentNormal

from coxq_torchrl.checkpoints.store import (
    latest_checkpoint,
    load_checkpoint_state,
)
from coxq_torchrl.collectors import make_collector
from coxq_torchrl.modules.ppo_networks import make_ppo_networks
from coxq_torchrl.objectives.pid_lagrangian import PIDLagrangian
from coxq_torchrl.objectives.ppo_lag import PPOLagLoss
from coxq_torchrl.trainers.guards import check_update
from coxq_torchrl.trainers.trainer import Trainer

__all__ = ["OnPolicyTrainer", "make_trainer"]

log = logging.getLogger(__name__)

ON_POLICY_LOSSES = ("cppo_pid",)


def make_trainer(
    cfg: DictConfig | dict[str, Any], run_dir: str | Path, overrides: list[str] | None = None
) -> Trainer:
    """The trainer ``algo.loss`` needs: :class:`OnPolicyTrainer` for CPPO-PID, else
    :class:`~coxq_torchrl.trainers.Trainer` (with ``checkpoint.resume``, the saved run's)."""
    loss, loaded = cfg["algo"]["loss"], None
    resume = cfg["checkpoint"]["resume"] if "checkpoint" in cfg else None
    if resume:
        ckpt = latest_checkpoint(resume)
        loaded = (ckpt, load_checkpoint_state(ckpt))
        loss = loaded[1]["config"]["algo"]["loss"]
    cls = OnPolicyTrainer if loss in ON_POLICY_LOSSES else Trainer
    return cls(cfg, run_dir, overrides=overrides, loaded=loaded)


class OnPolicyTrainer(Trainer):
    """Train CPPO-PID as one config describes it (``algo=cppo_pid``).

    The off-policy :class:`~coxq_torchrl.trainers.Trainer`'s loop, config checks, guards,
    signals, checkpoints, resume, metrics and evaluation, with the learner replaced: PPO
    networks, the PID Lagrangian and PPO epochs on each rollout instead of a replay buffer.

    Args:
        cfg: a composed config with ``algo.loss=cppo_pid``.
        run_dir: where logs and checkpoints go (a resumed run's own directory instead).
        overrides, loaded: as for :class:`~coxq_torchrl.trainers.Trainer`.

    Examples:
        >>> from hydra import compose, initialize_config_dir  # doctest: +SKIP
        >>> with initialize_config_dir("/path/to/configs", version_base="1.3"):  # doctest: +SKIP
        ...     cfg = compose("config", ["algo=cppo_pid", "env=ToyHazard-v0"])
        >>> OnPolicyTrainer(cfg, run_dir="runs/ppo").run()  # doctest: +SKIP
    """

    def __init__(
        self,
        cfg: DictConfig | dict[str, Any],
        run_dir: str | Path,
        overrides: list[str] | None = None,
        *,
        loaded: tuple[Path, dict[str, Any]] | None = None,
    ) -> None:
        resume = cfg["checkpoint"]["resume"] if "checkpoint" in cfg else None
        loss = cfg["algo"]["loss"]
        if loss not in ON_POLICY_LOSSES and not resume:  # a resume checks the saved config
            raise ValueError(
                f"OnPolicyTrainer trains algo.loss in {list(ON_POLICY_LOSSES)}, got "
                f"{loss!r}; use Trainer (or make_trainer)."
            )
        super().__init__(cfg, run_dir, overrides=overrides, loaded=loaded)

    # ------------------------------------------------------------------ construction
    def _build_learner(self) -> None:
        cfg = self.cfg
        self.cost_floor = None  # cppo_pid sets λ from its own PID controller
        algo, ppo, pid = cfg["algo"], cfg["algo"]["ppo"], cfg["algo"]["pid"]
        obs_dim = self.train_env.observation_spec["observation"].shape[-1]
        act_dim = self.train_env.action_spec_unbatched.shape[-1]
        self.nets = make_ppo_networks(
            obs_dim,
            act_dim,
            num_cells=algo["hidden"],
            log_std_init=ppo["log_std_init"],
            normalize_observations=ppo["normalize_observations"],
        ).to(self.device)
        self.actor = self.policy = self.nets.actor
        self.pid = PIDLagrangian(
            cfg["env"]["episode_cost_limit"],
            kp=pid["kp"], ki=pid["ki"], kd=pid["kd"], d_delay=pid["d_delay"],
            p_ema=pid["p_ema"], d_ema=pid["d_ema"], norm=pid["norm"],
            lambda_init=pid["lambda_init"], lambda_max=pid["lambda_max"],
        )
        self.loss = PPOLagLoss(
            self.nets.actor,
            self.nets.critic,
            self.nets.cost_critic,
            self.pid,
            gamma=cfg["env"]["gamma"],
            gae_lambda=ppo["gae_lambda"],
            cost_gae_lambda=ppo["cost_gae_lambda"],
            clip_epsilon=ppo["clip_epsilon"],
            entropy_coef=ppo["entropy_coef"],
            critic_l2=ppo["critic_l2"],
        )
        optim = cfg["optim"]
        self._groups = {
            "actor": list(self.nets.actor.parameters()),
            "critic": list(self.nets.critic.parameters()),
            "cost_critic": list(self.nets.cost_critic.parameters()),
        }
        self.optimizers = {
            "actor": torch.optim.Adam(self._groups["actor"], lr=optim["lr_actor"]),
            "critic": torch.optim.Adam(
                self._groups["critic"] + self._groups["cost_critic"], lr=optim["lr_critic"]
            ),
        }
        iterations = math.ceil(cfg["frames"] / cfg["collector"]["frames_per_batch"])
        self.scheduler = (
            torch.optim.lr_scheduler.LinearLR(
                self.optimizers["actor"], 1.0, 0.0, total_iters=iterations
            )
            if ppo["lr_decay"]
            else None
        )
        self.replay = None  # on-policy: each rollout is used once, then dropped
        self.utd_carry = 0.0  # (unused: one PPO update per rollout)
        self.iterations = 0
        self.recent_costs: collections.deque[float] = collections.deque(maxlen=pid["cost_window"])

    # ------------------------------------------------------------------ state
    def state_dict(self, collector) -> dict[str, Any]:
        """Everything an exact resume needs (the rollout is consumed when this is called)."""
        state = super().state_dict(collector)
        for key in ("loss", "actor", "replay_capacity"):
            state.pop(key, None)
        state.update({
            "iterations": self.iterations,
            "nets": self.nets.state_dict(),
            "pid": self.pid.state_dict(),
            "scheduler": None if self.scheduler is None else self.scheduler.state_dict(),
            "recent_costs": list(self.recent_costs),
        })
        return state

    def _load_learner_state(self, state: dict[str, Any]) -> None:
        self.nets.load_state_dict(state["nets"])
        self.pid.load_state_dict(state["pid"])
        self._load_loop_state(state)  # the optimisers first: the scheduler's state follows them
        if self.scheduler is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        self.recent_costs.extend(state["recent_costs"])
        self.iterations = state["iterations"]

    # ------------------------------------------------------------------ loop pieces
    def _make_collector(self) -> Collector:
        cfg = self.cfg
        self._frames_per_batch = cfg["collector"]["frames_per_batch"]
        return make_collector(
            self.train_env,
            self.actor,
            frames_per_batch=cfg["collector"]["frames_per_batch"],
            total_frames=cfg["frames"] - self.frames,
            device=self.device,
        )

    def _learn(self, batch: TensorDictBase, collector) -> None:
        """One iteration: the episodes' costs for the PID controller, then PPO on the rollout."""
        self._observe_episode_costs(batch)
        self._update(batch)
        self.iterations += 1

    def _observe_episode_costs(self, batch: TensorDictBase) -> None:
        done = batch.get(("next", "done")).squeeze(-1)
        if done.any():
            self.recent_costs.extend(batch.get(("next", "episode_cost")).squeeze(-1)[done].tolist())

    def _update(self, rollout: TensorDictBase) -> None:
        """λ from the recent episodic cost, then PPO epochs on this rollout."""
        ppo = self.cfg["algo"]["ppo"]
        if self.recent_costs:  # no episode has ended yet: λ keeps its value
            self.pid.update(sum(self.recent_costs) / len(self.recent_costs))
        rollout = rollout.to(self.device)
        self.loss.compute_advantages(rollout)
        flat = rollout.reshape(-1)
        old = IndependentNormal(flat.get("loc"), flat.get("scale"))
        n, batch_size = flat.shape[0], self.cfg["optim"]["batch_size"]
        epochs, kl = 0, 0.0
        for _ in range(ppo["epochs"]):
            for idx in torch.randperm(n, device=self.device).split(batch_size):
                out = self.loss(flat[idx])
                total = (
                    out["loss_objective"] + out["loss_entropy"] + out["loss_critic"]
                    + out["loss_cost_critic"]
                )
                total.backward()
                check_update(out, self.optimizers, frame=self.frames, update=self.updates,
                             last_checkpoint=self.last_checkpoint)
                for params in self._groups.values():
                    torch.nn.utils.clip_grad_norm_(params, ppo["max_grad_norm"])
                for opt in self.optimizers.values():
                    opt.step()
                    opt.zero_grad(set_to_none=True)
                self.updates += 1
            epochs += 1
            with torch.no_grad():
                new = self.actor.get_dist(flat.select(*self.actor.in_keys).copy())
                kl = float(torch.distributions.kl_divergence(old, new).mean())
            if kl > ppo["target_kl"]:
                break
        if self.scheduler is not None:
            self.scheduler.step()
        # After the epochs: the rollout's log-probs were taken with the previous statistics.
        self.nets.obs_norm.update(flat.get("observation"))
        self._last_loss = {
            "loss/actor": float((out["loss_objective"] + out["loss_entropy"]).detach()),
            "loss/qvalue": float(out["loss_critic"].detach()),
            "loss/cost_qvalue": float(out["loss_cost_critic"].detach()),
            "loss/entropy": float(out["entropy"]),
            "constraint/lambda": self.pid.multiplier,
        }
        log.debug("iteration %d: %d PPO epochs, KL %.4f", self.iterations, epochs, kl)

    def _train_metrics(self, fps: float) -> dict[str, float]:
        values = self.metrics.flush(self.frames, self.cfg["env"]["episode_cost_limit"])
        values.pop("train/shielded_frac")  # no shield on-policy
        values.update(self._last_loss)
        values.update({
            "time/fps": fps,
            "time/collect_s": self.timers["collect"],
            "time/update_s": self.timers["update"],
            "time/eval_s": self.timers["eval"],
            "time/updates": float(self.updates),
        })
        return values
