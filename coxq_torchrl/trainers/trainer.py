"""The off-policy training loop: collect, store, update, evaluate, log, checkpoint.

The trainer wires the library's parts and holds no algorithm math: the loss computes every
term, the exploration module shifts actions, ``CostRecentBudget`` adapts δ, TorchRL's
``Collector`` and ``TensorDictReplayBuffer`` move the data.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig
from tensordict import TensorDictBase
from tensordict.utils import unravel_key
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.data import TensorDictReplayBuffer

from coxq_torchrl.checkpoints.store import latest_checkpoint, load_checkpoint_state
from coxq_torchrl.collectors import make_collector, make_replay_buffer
from coxq_torchrl.configs.resume import resume_config
from coxq_torchrl.configs.validation import validate_config
from coxq_torchrl.evaluation.episodes import evaluate_episodes
from coxq_torchrl.trainers import builders
from coxq_torchrl.trainers.guards import (
    check_update,
    collection_error,
    evaluation_error,
)
from coxq_torchrl.trainers.metrics import TrainMetrics, loss_metrics
from coxq_torchrl.trainers.progress import logging_above, make_progress_bar, restart_rate
from coxq_torchrl.trainers.resumable import ResumableTrainer
from coxq_torchrl.trainers.run_log import RunLog
from coxq_torchrl.trainers.signals import Interrupted, StopOnSignal
from coxq_torchrl.trainers.update_step import make_grad_step, step_optimizers
from coxq_torchrl.transforms import CostRecentBudget, NonFiniteSignalError
from coxq_torchrl.utils import seed_everything

__all__ = ["Trainer"]

log = logging.getLogger(__name__)


class Trainer(ResumableTrainer):
    """Train COX-Q (or a variant) as one config describes it.

    The loop: collect a batch (:func:`~coxq_torchrl.collectors.make_collector`), store what the
    loss reads (:func:`~coxq_torchrl.collectors.make_replay_buffer`), update, sync the
    collector workers' weights (and δ), then log, evaluate and checkpoint on their cadences.
    Checkpoint state and resume: :class:`~coxq_torchrl.trainers.resumable.ResumableTrainer`.

    Args:
        cfg: a composed config (``coxq_torchrl/configs/config.yaml`` and its groups);
            validated here, before anything is built.
        run_dir: where logs, checkpoints and (with ``replay.memmap``) the buffer go. With
            ``checkpoint.resume`` set, the resumed run's directory is used instead.
        overrides: with ``checkpoint.resume``, the command-line overrides of this call
            (``key=value`` strings): the run continues with its saved config and takes only
            these keys from ``cfg``, if they are safe to change
            (:data:`~coxq_torchrl.configs.resume.SAFE_ON_RESUME`). ``None``: every key of
            ``cfg`` must match the saved config, except the safe ones.
        loaded: ``(checkpoint dir, state)`` of ``checkpoint.resume`` when the caller has
            already verified and loaded it (:func:`make_trainer` does, to pick the trainer),
            so that the checkpoint is read and checksummed once.

    Examples:
        >>> from hydra import compose, initialize_config_dir  # doctest: +SKIP
        >>> with initialize_config_dir("/path/to/configs", version_base="1.3"):  # doctest: +SKIP
        ...     cfg = compose("config", ["env=ToyHazard-v0", "frames=2000"])
        >>> Trainer(cfg, run_dir="runs/demo").run()  # doctest: +SKIP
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
        if resume and loaded is None:
            ckpt = latest_checkpoint(resume)
            loaded = (ckpt, load_checkpoint_state(ckpt))
        self.resume_from, self._resume_state = loaded if resume else (None, None)
        if self._resume_state is None:
            cfg = validate_config(cfg)
        else:
            requested = validate_config(cfg, whole=False)
            # The saved config is validated first, so keys added since it was saved compare
            # as their defaults rather than as absent; key by key only, so a rule added since
            # (checked below on the config resumed with) does not refuse the checkpoint itself.
            saved = validate_config(self._resume_state["config"], whole=False)
            cfg = validate_config(resume_config(saved, requested, overrides))
        self.cfg = cfg
        # A resumed run keeps writing into the run it continues (<run>/checkpoints/frames_N).
        self.run_dir = self.resume_from.parent.parent if self.resume_from else Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        # The newest intact checkpoint on disk: named when training diverges.
        self.last_checkpoint: Path | None = self.resume_from
        self.last_eval: dict[str, float] = {}
        # The frame the last evaluation ran at (None: none ran), for the end-of-run summary.
        self.last_eval_frame: int | None = None
        torch.set_num_threads(cfg["threads"])
        self.device = torch.device(cfg["device"])
        seed_everything(cfg["seed"])

        self.train_env = builders.make_train_env(cfg)
        self.eval_env = builders.make_eval_env(cfg) if cfg["eval"]["every_frames"] else None
        self.frames = 0
        self.updates = 0
        self.evals = 0
        self.metrics = TrainMetrics()
        self.timers = {"collect": 0.0, "update": 0.0, "eval": 0.0}
        self._last_loss: dict[str, float] = {}
        self._build_learner()
        if self._resume_state is not None:
            self._load_learner_state(self._resume_state)
        self.run_log = RunLog(cfg, self.run_dir)

    # ------------------------------------------------------------------ construction
    def _build_learner(self) -> None:
        """The algorithm's parts (a subclass for another family of algorithms overrides this,
        :meth:`_learn`, :meth:`state_dict` and :meth:`_load_learner_state`)."""
        cfg = self.cfg
        self.actor, self.loss, self.updater = builders.make_loss(cfg, self.train_env, self.device)
        self.policy = builders.make_policy(
            cfg, self.actor, self.loss, action_spec=self.train_env.action_spec_unbatched)
        self.optimizers = builders.make_optimizers(cfg, self.loss)
        self.replay = self._make_replay()
        self.q_cost_limit = builders.q_cost_limit(cfg)
        self.utd_carry = 0.0
        self._grad_step = self._make_grad_step()
        transforms = self.train_env.transform
        self._budget = next((t for t in transforms if isinstance(t, CostRecentBudget)), None)
        self.cost_floor = builders.make_cost_floor(cfg)

    def _make_replay(self) -> TensorDictReplayBuffer:
        size = self._replay_capacity()
        scratch = None
        if self.cfg["replay"]["memmap"]:
            scratch = self.run_dir / "replay_memmap"
            # Scratch space only: a resumed run reloads the buffer from its checkpoint copy.
            shutil.rmtree(scratch, ignore_errors=True)
        # Only what the loss reads: no exploration diagnostics, no (shifted) loc/scale (raw
        # observations when they are normalised: the buffer renormalises on sampling).
        return make_replay_buffer(
            size, self.cfg["optim"]["batch_size"], keys=self.loss.in_keys,
            memmap_dir=scratch, env=self.train_env, device=self.device,
            cost_priority=self.cfg["replay"]["cost_priority"],
            cost_key=unravel_key(("next", self.loss.tensor_keys.cost)),
        )

    def _make_grad_step(self):
        optim = self.cfg["optim"]
        return make_grad_step(
            self.loss,
            compile=optim["compile"],
            precision=optim["precision"],
            cudagraphs=optim["cudagraphs"],
            device=self.device,
        )

    def _make_collector(self) -> Collector | MultiSyncCollector:
        cfg, col = self.cfg, self.cfg["collector"]
        remaining = cfg["frames"] - self.frames
        fpb = min(col["frames_per_batch"], max(remaining, col["num_envs"]))
        self._frames_per_batch = fpb
        env = self.train_env
        if col["workers"]:
            # The workers' envs have no budget of their own: δ is this process's budget,
            # adapted from every batch and sent to the workers with the weights.
            seeds = [cfg["seed"] + 1000 * (i + 1) for i in range(col["workers"])]
            env = [builders.TrainEnvFactory(cfg, seed) for seed in seeds]
        return make_collector(
            env, self.policy, frames_per_batch=fpb, total_frames=remaining,
            init_random_frames=max(0, col["warmup_frames"] - self.frames),
            workers=col["workers"], budget=self._budget, device=self.device,
        )

    # ------------------------------------------------------------------ loop pieces
    def _learn(self, batch: TensorDictBase, collector) -> None:
        """What a collected batch is used for: store it, update, sync the workers' weights
        (and δ)."""
        self._store(batch)
        if self.cost_floor is not None:
            # The random warm-up's costs fill the window; only the policy's move the controller.
            warm = self.frames - batch.numel() >= self.cfg["collector"]["warmup_frames"]
            self.cost_floor.update(batch, control=warm)
            self.cost_floor.apply_(self.loss.lagrange)
        self._update(batch.numel())
        if self.cfg["collector"]["workers"]:
            collector.update_policy_weights_()

    def _store(self, batch: TensorDictBase) -> None:
        self.replay.extend(batch)  # the buffer keeps only what the loss reads

    def _update(self, n_frames: int) -> None:
        batch_size = self.cfg["optim"]["batch_size"]
        if self.frames < self.cfg["collector"]["warmup_frames"] or len(self.replay) < batch_size:
            return
        self.utd_carry += self.cfg["optim"]["utd"] * n_frames
        n_updates, self.utd_carry = int(self.utd_carry), self.utd_carry - int(self.utd_carry)
        delay = self.cfg["optim"]["policy_delay"]
        lambda_frozen = self.cfg["optim"]["lambda_frozen_updates"]
        # A CUDA graph keeps its gradient buffers: zero them in place. It also checks the
        # update once per batch (after its last update), so the GPU never waits on the host.
        graphs = self.cfg["optim"]["cudagraphs"]
        for i in range(n_updates):
            sample = self.replay.sample().to(self.device)
            out = self._grad_step(sample)
            if not graphs or i == n_updates - 1:
                check_update(out, self.optimizers, frame=self.frames, update=self.updates,
                             last_checkpoint=self.last_checkpoint)
            step_optimizers(self.optimizers, self.updates, policy_delay=delay,
                            lambda_frozen_updates=lambda_frozen, set_to_none=not graphs)
            self.updater.step()
            self.updates += 1
        if n_updates:
            self.loss.project_multiplier_()
            self._last_loss = loss_metrics(out)

    def evaluate(self) -> dict[str, float]:
        """``eval.episodes`` deterministic episodes (one per eval-env copy), from fresh resets.

        Raises:
            TrainingDiverged: the evaluation env emitted a non-finite reward, cost or
                observation (naming the evaluation, the key, the episode and the frame).
        """
        builders.sync_observation_norm(self.train_env, self.eval_env)  # frozen train stats
        try:
            self.last_eval = evaluate_episodes(
                self.eval_env, self.actor, horizon=self.cfg["env"]["horizon"],
                seed=self.cfg["seed"] + builders.EVAL_SEED_OFFSET + self.evals,
            )
        except NonFiniteSignalError as err:
            raise evaluation_error(err, evaluation=self.evals + 1, frame=self.frames,
                                   last_checkpoint=self.last_checkpoint) from None
        self.evals += 1
        self.last_eval_frame = self.frames
        return dict(self.last_eval)

    def _log(self, values: dict[str, float]) -> None:
        self.run_log.write(self.frames, values, last_checkpoint=self.last_checkpoint)

    def _train_metrics(self, fps: float) -> dict[str, float]:
        values = self.metrics.flush(self.frames, self.cfg["env"]["episode_cost_limit"])
        values.update(self._last_loss)
        values["constraint/cost_limit_q"] = self.q_cost_limit
        if not self.cfg["algo"]["shield"]["enabled"]:
            values.pop("train/shielded_frac")
        if self.cost_floor is not None:
            values["constraint/lambda_floor"] = self.cost_floor.value
            values["constraint/recent_episode_cost"] = self.cost_floor.recent_episode_cost
        if self._budget is not None:
            values["cox/delta"] = self._budget.delta
            values["cox/recent_cost"] = self._budget.recent_cost
        elif self.cfg["algo"]["exploration"]["mode"] != "none":
            values["cox/delta"] = self.cfg["algo"]["exploration"]["delta"]
        values.update({
            "time/fps": fps,
            "time/collect_s": self.timers["collect"],
            "time/update_s": self.timers["update"],
            "time/eval_s": self.timers["eval"],
            "time/updates": float(self.updates),
        })
        return values

    def _collect(self, collector):
        """The collector's batches; a non-finite env output stops training with its frame."""
        it = iter(collector)
        while True:
            try:
                batch = next(it)
            except StopIteration:
                return
            except NonFiniteSignalError as err:
                raise collection_error(
                    err, frames_before=self.frames,
                    frames_per_batch=self._frames_per_batch,
                    num_envs=self.cfg["collector"]["num_envs"],
                    last_checkpoint=self.last_checkpoint,
                ) from None
            yield batch

    # ------------------------------------------------------------------ run
    @property
    def history(self) -> list[dict[str, float]]:
        """The rows logged so far (``{"frames": ..., metric: value}``), what :meth:`run` returns."""
        return self.run_log.history

    @property
    def finished(self) -> bool:
        """Whether ``frames`` transitions were collected (a resumed finished run is)."""
        return self.frames >= self.cfg["frames"]

    def run(self) -> list[dict[str, float]]:
        """Train until ``frames`` transitions were collected; returns the logged rows.

        A final checkpoint is written when training ends. On SIGINT or SIGTERM the current
        step finishes, a checkpoint is written and :class:`Interrupted` is raised.

        Raises:
            TrainingDiverged: a non-finite env output, loss term, gradient or metric.
            Interrupted: SIGINT or SIGTERM (after saving).
        """
        cfg = self.cfg
        if self.finished:
            return self.history
        self._wall_start = time.perf_counter()
        # A resumed run logs the rows after its checkpoint again; a fresh one starts empty.
        self.run_log.truncate(self.frames)
        collector = self._make_collector()
        if self._resume_state is not None:
            self._load_collector_state(collector, self._resume_state)
        every = {
            "log": cfg["logger"]["log_every_frames"],
            "eval": cfg["eval"]["every_frames"],
            "ckpt": cfg["checkpoint"]["every_frames"],
        }
        next_at = {k: _next_multiple(self.frames, v) for k, v in every.items()}
        warmup = cfg["collector"]["warmup_frames"]
        bar = make_progress_bar(cfg["frames"], self.frames, cfg["progress_bar"])
        window_start, window_frames = time.perf_counter(), self.frames
        ret = cost = math.nan
        try:
            with StopOnSignal() as stop, logging_above(bar):
                start = time.perf_counter()
                for batch in self._collect(collector):
                    self.timers["collect"] += time.perf_counter() - start
                    n = batch.numel()
                    in_warmup = self.frames < warmup
                    self.frames += n
                    self.metrics.observe_batch(batch)
                    t0 = time.perf_counter()
                    self._learn(batch, collector)
                    self.timers["update"] += time.perf_counter() - t0
                    if self.frames >= next_at["log"]:
                        now = time.perf_counter()
                        fps = (self.frames - window_frames) / max(now - window_start, 1e-9)
                        window_start, window_frames = now, self.frames
                        values = self._train_metrics(fps)
                        ret = values.get("train/episode_return", ret)
                        cost = values.get("train/episode_cost", cost)
                        self._log(values)
                        # The bar shows its own frames/s; the next redraw shows these.
                        bar.set_postfix(ret=f"{ret:.1f}", cost=f"{cost:.1f}", refresh=False)
                        next_at["log"] = _next_multiple(self.frames, every["log"])
                    if self.eval_env is not None and self.frames >= next_at["eval"]:
                        t0 = time.perf_counter()
                        values = self.evaluate()
                        self.timers["eval"] += time.perf_counter() - t0
                        self._log(values)
                        next_at["eval"] = _next_multiple(self.frames, every["eval"])
                    if self.frames >= next_at["ckpt"] or self.finished:  # final one too
                        self._checkpoint(collector)
                        next_at["ckpt"] = _next_multiple(self.frames, every["ckpt"])
                    bar.update(n)
                    if in_warmup and self.frames >= warmup:
                        restart_rate(bar)
                    if stop.signum is not None:
                        if self.last_checkpoint is None or self.last_checkpoint.name != (
                            f"frames_{self.frames}"
                        ):
                            self._checkpoint(collector)
                        log.warning("stopped by signal %d at frame %d; checkpoint %s",
                                    stop.signum, self.frames, self.last_checkpoint)
                        raise Interrupted(stop.signum, self.last_checkpoint)
                    start = time.perf_counter()
        finally:
            bar.close()
            collector.shutdown()
            self.run_log.close()
        return self.history

    def summary(self) -> dict[str, Any]:
        """The end-of-training numbers: last evaluation vs D, collection cost vs the budget.

        ``evaluations`` is how many evaluations ran; with none, ``eval_return`` and
        ``eval_cost`` are NaN and ``eval_frame`` is ``None``. ``eval_frame`` is the frame the
        reported evaluation ran at.
        """
        totals = self.metrics
        return {
            "frames": self.frames,
            "updates": self.updates,
            "evaluations": self.evals,
            "eval_frame": self.last_eval_frame,
            "eval_return": self.last_eval.get("eval/return", math.nan),
            "eval_cost": self.last_eval.get("eval/cost", math.nan),
            "eval_every_frames": self.cfg["eval"]["every_frames"],
            "episode_cost_limit": self.cfg["env"]["episode_cost_limit"],
            "cumulative_cost": totals.cumulative_cost,
            "budget_cumulative": self.cfg["env"]["episode_cost_limit"] * totals.episodes,
            "episodes": totals.episodes,
            "wall_s": time.perf_counter() - getattr(self, "_wall_start", time.perf_counter()),
            "run_dir": str(self.run_dir),
            "checkpoint": None if self.last_checkpoint is None else str(self.last_checkpoint),
        }

    def close(self) -> None:
        """Release the envs (worker processes of batched envs)."""
        for env in (self.train_env, self.eval_env):
            if env is not None and not env.is_closed:
                env.close()


def _next_multiple(frames: int, every: int) -> float:
    """The first multiple of ``every`` after ``frames`` (``inf`` for ``every == 0``: never)."""
    return (frames // every + 1) * every if every else math.inf

