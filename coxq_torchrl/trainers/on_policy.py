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
import random
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs.utils import ExplorationType
from torchrl.modules import IndependentNormal
from tqdm.auto import tqdm

from coxq_torchrl.envs.state import UnsupportedEnvState, get_env_state
from coxq_torchrl.modules.ppo_networks import make_ppo_networks
from coxq_torchrl.objectives.pid_lagrangian import PIDLagrangian
from coxq_torchrl.objectives.ppo_lag import PPOLagLoss
from coxq_torchrl.trainers import builders
from coxq_torchrl.trainers.checkpoint import (
    latest_checkpoint,
    load_checkpoint_state,
    save_checkpoint,
)
from coxq_torchrl.trainers.config import validate_config
from coxq_torchrl.trainers.metrics import TrainMetrics
from coxq_torchrl.trainers.trainer import Trainer
from coxq_torchrl.utils import seed_everything

__all__ = ["OnPolicyTrainer", "make_trainer"]

log = logging.getLogger(__name__)

ON_POLICY_LOSSES = ("cppo_pid",)


def make_trainer(cfg: DictConfig | dict[str, Any], run_dir: str | Path):
    """The trainer ``algo.loss`` needs: :class:`OnPolicyTrainer` for CPPO-PID, else
    :class:`~coxq_torchrl.trainers.Trainer`."""
    loss = cfg["algo"]["loss"] if "algo" in cfg and "loss" in cfg["algo"] else None
    return (OnPolicyTrainer if loss in ON_POLICY_LOSSES else Trainer)(cfg, run_dir)


class OnPolicyTrainer:
    """Train CPPO-PID as one config describes it (``algo=cppo_pid``).

    Args:
        cfg: a composed config; validated here, before anything is built.
        run_dir: where logs and checkpoints go (a resumed run keeps its own).

    Examples:
        >>> from hydra import compose, initialize_config_dir  # doctest: +SKIP
        >>> with initialize_config_dir("/path/to/configs", version_base="1.3"):  # doctest: +SKIP
        ...     cfg = compose("config", ["algo=cppo_pid", "env=ToyHazard-v0", "frames=20000",
        ...                              "collector.frames_per_batch=2000"])
        >>> OnPolicyTrainer(cfg, run_dir="runs/ppo").run()  # doctest: +SKIP
    """

    # The off-policy trainer's logging, evaluation and resume plumbing, shared as-is: they
    # read only cfg, run_dir, frames, evals, history, logger, actor and the envs.
    _make_logger = Trainer._make_logger
    _log = Trainer._log
    _truncate_csv_logs = Trainer._truncate_csv_logs
    _load_collector_state = Trainer._load_collector_state
    evaluate = Trainer.evaluate

    def __init__(self, cfg: DictConfig | dict[str, Any], run_dir: str | Path) -> None:
        self.cfg = cfg = validate_config(cfg)
        if cfg["algo"]["loss"] not in ON_POLICY_LOSSES:
            raise ValueError(
                f"OnPolicyTrainer trains algo.loss in {list(ON_POLICY_LOSSES)}, got "
                f"{cfg['algo']['loss']!r}; use Trainer (or make_trainer)."
            )
        resume = cfg["checkpoint"]["resume"]
        self.resume_from = latest_checkpoint(resume) if resume else None
        self.run_dir = self.resume_from.parent.parent if self.resume_from else Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.set_num_threads(cfg["threads"])
        self.device = torch.device(cfg["device"])
        seed_everything(cfg["seed"])

        algo, ppo, pid = cfg["algo"], cfg["algo"]["ppo"], cfg["algo"]["pid"]
        self.train_env = builders.make_train_env(cfg)
        self.eval_env = builders.make_eval_env(cfg) if cfg["eval"]["every_frames"] else None
        obs_dim = self.train_env.observation_spec["observation"].shape[-1]
        act_dim = self.train_env.action_spec_unbatched.shape[-1]
        self.nets = make_ppo_networks(
            obs_dim,
            act_dim,
            num_cells=algo["hidden"],
            log_std_init=ppo["log_std_init"],
            normalize_observations=ppo["normalize_observations"],
        ).to(self.device)
        self.actor = self.nets.actor
        self.pid = PIDLagrangian(
            cfg["env"]["cost_limit"],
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
        self.frames = self.updates = self.iterations = self.evals = 0
        self.recent_costs: collections.deque[float] = collections.deque(maxlen=pid["cost_window"])
        self.metrics = TrainMetrics()
        self.timers = {"collect": 0.0, "update": 0.0, "eval": 0.0}
        self.history: list[dict[str, float]] = []
        self._last_loss: dict[str, float] = {}
        self._resume_state = load_checkpoint_state(self.resume_from) if self.resume_from else None
        if self._resume_state is not None:
            self._load_learner_state(self._resume_state)
        self.logger = self._make_logger()

    # ------------------------------------------------------------------ state
    def state_dict(self, collector) -> dict[str, Any]:
        """Everything an exact resume needs (the rollout is consumed when this is called)."""
        env_state = carrier = None
        try:
            env_state = get_env_state(self.train_env)
            carrier = getattr(collector, "_carrier", None)
            carrier = None if carrier is None else carrier.clone()
        except UnsupportedEnvState as err:
            log.warning("checkpoint without env state (episodes restart on resume): %s", err)
        return {
            "frames": self.frames,
            "updates": self.updates,
            "iterations": self.iterations,
            "evals": self.evals,
            "nets": self.nets.state_dict(),
            "pid": self.pid.state_dict(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers.items()},
            "scheduler": None if self.scheduler is None else self.scheduler.state_dict(),
            "recent_costs": list(self.recent_costs),
            "env_transform": self.train_env.transform.state_dict(),
            "env_state": env_state,
            "carrier": carrier,
            "metrics": self.metrics.state_dict(),
            "timers": dict(self.timers),
            "rng": {
                "python": random.getstate(),
                "numpy": np.random.get_state(),
                "torch": torch.get_rng_state(),
                "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
            },
            "config": self.cfg,
        }

    def _load_learner_state(self, state: dict[str, Any]) -> None:
        if state["config"]["algo"] != self.cfg["algo"] or state["config"]["env"] != self.cfg["env"]:
            raise ValueError(
                f"checkpoint.resume: the checkpoint was written by algo "
                f"{state['config']['algo']['name']!r} on env {state['config']['env']['name']!r} "
                f"with other settings; resume with the same algo and env config."
            )
        saved_fpb = state["config"]["collector"]["frames_per_batch"]
        if saved_fpb != self.cfg["collector"]["frames_per_batch"]:
            raise ValueError(
                f"collector.frames_per_batch={self.cfg['collector']['frames_per_batch']} differs "
                f"from the checkpoint's rollout length {saved_fpb}; resume with {saved_fpb}."
            )
        self.nets.load_state_dict(state["nets"])
        self.pid.load_state_dict(state["pid"])
        for name, opt in self.optimizers.items():
            opt.load_state_dict(state["optimizers"][name])
        if self.scheduler is not None:
            self.scheduler.load_state_dict(state["scheduler"])
        self.recent_costs.extend(state["recent_costs"])
        self.train_env.transform.load_state_dict(state["env_transform"])
        self.frames, self.updates = state["frames"], state["updates"]
        self.iterations, self.evals = state["iterations"], state["evals"]
        self.metrics.load_state_dict(state["metrics"])
        self.timers.update(state["timers"])

    # ------------------------------------------------------------------ loop pieces
    def _make_collector(self) -> Collector:
        cfg = self.cfg
        return Collector(
            self.train_env,
            self.actor,
            frames_per_batch=cfg["collector"]["frames_per_batch"],
            total_frames=cfg["frames"] - self.frames,
            exploration_type=ExplorationType.RANDOM,
            policy_device=self.device,
            storing_device="cpu",
            env_device="cpu",
            auto_register_policy_transforms=False,
        )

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
        values = self.metrics.flush(self.frames, self.cfg["env"]["cost_limit"])
        values.update(self._last_loss)
        values.update({
            "time/fps": fps,
            "time/collect_s": self.timers["collect"],
            "time/update_s": self.timers["update"],
            "time/eval_s": self.timers["eval"],
            "time/updates": float(self.updates),
        })
        return values

    def _checkpoint(self, collector) -> None:
        save_checkpoint(self.run_dir, self.frames, self.state_dict(collector))

    # ------------------------------------------------------------------ run
    def run(self) -> list[dict[str, float]]:
        """Train until ``frames`` transitions were collected; returns the logged rows."""
        cfg = self.cfg
        if self.frames >= cfg["frames"]:
            return self.history
        if self._resume_state is not None and cfg["logger"]["backend"] == "csv":
            self._truncate_csv_logs()
        collector = self._make_collector()
        if self._resume_state is not None:
            self._load_collector_state(collector, self._resume_state)
        every = {
            "log": cfg["logger"]["log_every_frames"],
            "eval": cfg["eval"]["every_frames"],
            "ckpt": cfg["checkpoint"]["every_frames"],
        }
        next_at = {k: (self.frames // v + 1) * v if v else math.inf for k, v in every.items()}
        bar = tqdm(total=cfg["frames"], initial=self.frames, disable=not cfg["progress_bar"],
                   unit="frames", dynamic_ncols=True)
        window_start, window_frames = time.perf_counter(), self.frames
        try:
            start = time.perf_counter()
            for batch in collector:
                self.timers["collect"] += time.perf_counter() - start
                n = batch.numel()
                self.frames += n
                self.metrics.observe_batch(batch)
                self._observe_episode_costs(batch)
                t0 = time.perf_counter()
                self._update(batch)
                self.iterations += 1
                self.timers["update"] += time.perf_counter() - t0
                if self.frames >= next_at["log"]:
                    now = time.perf_counter()
                    fps = (self.frames - window_frames) / max(now - window_start, 1e-9)
                    window_start, window_frames = now, self.frames
                    self._log(self._train_metrics(fps))
                    while next_at["log"] <= self.frames:
                        next_at["log"] += every["log"]
                if self.eval_env is not None and self.frames >= next_at["eval"]:
                    t0 = time.perf_counter()
                    values = self.evaluate()
                    self.timers["eval"] += time.perf_counter() - t0
                    self._log(values)
                    while next_at["eval"] <= self.frames:
                        next_at["eval"] += every["eval"]
                if self.frames >= next_at["ckpt"]:
                    self._checkpoint(collector)
                    while next_at["ckpt"] <= self.frames:
                        next_at["ckpt"] += every["ckpt"]
                bar.update(n)
                start = time.perf_counter()
        finally:
            bar.close()
            collector.shutdown()
            if self.logger is not None and hasattr(self.logger, "close"):
                self.logger.close()
        return self.history

    def close(self) -> None:
        """Release the envs."""
        for env in (self.train_env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()
