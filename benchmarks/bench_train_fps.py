"""Training throughput of the train_coxq loop: frames/s after warm-up, eager vs compiled.

Runs the real Trainer (default algo = COX-Q, paper velocity setting) on a task for
``--warmup`` random frames and then ``--frames`` training frames (UTD 1, batch 256), and reports
the frames/s of the training phase (collection + exploration + one update per frame). All
configurations run in this one process, one after the other.

    python benchmarks/bench_train_fps.py [--env SafetyHopperVelocity-v1] [--frames 300]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from hydra import compose, initialize_config_dir

from coxq_torchrl.trainers import Trainer

CONFIGS = Path(__file__).resolve().parents[1] / "coxq_torchrl" / "configs"


def measure(env: str, warmup: int, frames: int, threads: int, compile_: bool, extra) -> float:
    overrides = [
        f"env={env}", f"frames={warmup + frames}", f"collector.warmup_frames={warmup}",
        f"threads={threads}", f"optim.compile={str(compile_).lower()}", "eval.every_frames=0",
        "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false",
        f"logger.log_every_frames={warmup}", *extra,
    ]
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("config", overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(cfg, run_dir)
        marks = {}
        original = trainer._update

        def timed_update(n: int) -> None:
            # Start the clock once warm-up ends (and compilation happened on the first update).
            original(n)
            if trainer.updates >= 3 and "start" not in marks:
                marks["start"], marks["frames"] = time.perf_counter(), trainer.frames

        trainer._update = timed_update
        try:
            trainer.run()
        finally:
            trainer.close()
        return (trainer.frames - marks["frames"]) / (time.perf_counter() - marks["start"])


def measure_torchrl_tqc(env_name: str, warmup: int, frames: int, threads: int) -> float:
    """TorchRL's own TQC, sota-implementation style: Collector, replay buffer, TQCLoss (5 x 25
    quantiles, drop 2 per net), SoftUpdate, one Adam per group, UTD 1, batch 256. Same env,
    same network sizes, no cost critics, no exploration shift."""
    import torch
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.objectives import SoftUpdate, TQCLoss

    from coxq_torchrl.envs import make_env
    from coxq_torchrl.modules import make_quantile_critic, make_tanh_normal_actor

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    env = make_env(env_name, seed=0)
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    actor = make_tanh_normal_actor(obs_dim, env.action_spec_unbatched)
    loss = TQCLoss(actor, make_quantile_critic(obs_dim, act_dim, 25), num_qvalue_nets=5,
                   top_quantiles_to_drop_per_net=2)
    loss.make_value_estimator(gamma=0.99)
    updater = SoftUpdate(loss, tau=0.005)
    optims = [
        torch.optim.Adam(list(loss.actor_network_params.values(True, True)), lr=3e-4),
        torch.optim.Adam(list(loss.qvalue_network_params.values(True, True)), lr=3e-4),
        torch.optim.Adam([loss.log_alpha], lr=3e-4),
    ]
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(warmup + frames), batch_size=256)
    collector = Collector(env, actor, frames_per_batch=1, total_frames=warmup + frames,
                          init_random_frames=warmup)
    start, done = None, 0
    for i, batch in enumerate(collector):
        rb.extend(batch.reshape(-1).select(*loss.in_keys, strict=False))
        if i + 1 < warmup:
            continue
        out = loss(rb.sample())
        sum(v for k, v in out.items() if k.startswith("loss_")).backward()
        for opt in optims:
            opt.step()
            opt.zero_grad()
        updater.step()
        done += 1
        if done == 3:
            start, start_frames = time.perf_counter(), i + 1
    collector.shutdown()
    return (warmup + frames - start_frames) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="SafetyHopperVelocity-v1")
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--no-compile", action="store_true")
    parser.add_argument("--torchrl-tqc", action="store_true",
                        help="also time TorchRL's plain TQC loop on the same env (reference)")
    parser.add_argument("overrides", nargs="*", help="extra hydra overrides")
    args = parser.parse_args()
    print(f"{args.env}: {args.warmup} warm-up frames, then {args.frames} training frames "
          f"(UTD 1, batch 256, default algo); overrides {args.overrides}")
    for threads in args.threads:
        for compile_ in ([False] if args.no_compile else [False, True]):
            fps = measure(args.env, args.warmup, args.frames, threads, compile_, args.overrides)
            mode = "compiled" if compile_ else "eager"
            print(f"  threads={threads} {mode:8s} {fps:7.2f} frames/s")
        if args.torchrl_tqc:
            fps = measure_torchrl_tqc(args.env, args.warmup, args.frames, threads)
            print(f"  threads={threads} TorchRL TQC loop (eager) {fps:7.2f} frames/s")


if __name__ == "__main__":
    main()
