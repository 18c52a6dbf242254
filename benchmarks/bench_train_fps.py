"""Training throughput of the train_coxq loop against the matrix-product floor of its update.

Runs the real Trainer (default algo = COX-Q, paper velocity setting) on a task for
``--warmup`` random frames and then ``--frames`` training frames (UTD 1, batch 256 unless
overridden), and reports the time per training frame (collection + exploration + one update
per frame). In the
same process, before and after each run, it times the floor: the matrix products of that
update alone (``bench_loss_update.floor_update`` at the run's sizes), and prints per-frame
time / (floor x UTD). With ``--repeats N`` the modes run in turn N times (interleaved, so a
change in the machine's load hits them alike) and the medians and their ratios to eager
follow.

    python benchmarks/bench_train_fps.py [--env SafetyHopperVelocity-v1] [--frames 300]
        [--modes eager,compiled,bf16,compile_policy] [--threads 1] [--repeats 1]
        [--malloc retain|default] [overrides ...]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loss_update import (  # noqa: E402
    MALLOC_CHOICES,
    MALLOC_HELP,
    Size,
    floor_update,
    set_malloc,
)

from coxq_torchrl.trainers import Trainer  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "coxq_torchrl" / "configs"
MODE_OVERRIDES = {
    "eager": ["optim.compile=false"],
    "compiled": ["optim.compile=true"],
    "bf16": ["optim.precision=bf16"],
    "compile_policy": ["collector.compile_policy=true"],  # the exploration step compiled
}


def time_floor(size: Size, rounds: int = 10) -> float:
    """Median seconds of the update's matrix products alone (fp32)."""
    step = floor_update(size, torch.device("cpu"))
    step(None)
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        step(None)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def measure(env: str, warmup: int, frames: int, threads: int, extra) -> tuple[float, float, float]:
    """``(seconds per training frame, floor seconds per update, UTD)`` of one run."""
    overrides = [
        f"env={env}", f"frames={warmup + frames}", f"collector.warmup_frames={warmup}",
        f"threads={threads}", "eval.every_frames=0",
        "checkpoint.every_frames=0", "logger.backend=", "progress_bar=false",
        f"logger.log_every_frames={warmup}", *extra,
    ]
    with initialize_config_dir(str(CONFIGS), version_base="1.3"):
        cfg = compose("config", overrides)
    with tempfile.TemporaryDirectory() as run_dir:
        trainer = Trainer(cfg, run_dir)
        algo = trainer.cfg["algo"]
        hidden = list(algo["hidden"])
        size = Size(
            obs=trainer.train_env.observation_spec["observation"].shape[-1],
            act=trainer.train_env.action_spec.shape[-1],
            n=algo["num_qvalue_nets"], m=algo["num_quantiles"], drop_r=0, drop_c=0,
            hidden=hidden[0], batch=trainer.cfg["optim"]["batch_size"], policy_delay=1,
        )
        floors = [time_floor(size)]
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
        per_frame = (time.perf_counter() - marks["start"]) / (trainer.frames - marks["frames"])
        floors.append(time_floor(size))
        return per_frame, statistics.median(floors), float(trainer.cfg["optim"]["utd"])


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
    parser.add_argument("--threads", type=int, nargs="+", default=[1])
    parser.add_argument("--modes", default="eager,compiled",
                        help=f"comma list from {','.join(MODE_OVERRIDES)}")
    parser.add_argument("--repeats", type=int, default=1,
                        help="rounds of all modes, interleaved; medians are printed")
    parser.add_argument("--torchrl-tqc", action="store_true",
                        help="also time TorchRL's plain TQC loop on the same env (reference)")
    parser.add_argument("--malloc", choices=MALLOC_CHOICES, default="retain", help=MALLOC_HELP)
    parser.add_argument("overrides", nargs="*", help="extra hydra overrides")
    args = parser.parse_args()
    modes = [m for m in args.modes.split(",") if m]
    bad = [m for m in modes if m not in MODE_OVERRIDES]
    if bad:
        parser.error(f"--modes: unknown {bad}; choose from {','.join(MODE_OVERRIDES)}")
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    malloc = set_malloc(args.malloc)
    print(f"{args.env}: {args.warmup} warm-up frames, then {args.frames} training frames "
          f"(UTD, batch and algo from the config); overrides {args.overrides}; malloc {malloc}")
    for threads in args.threads:
        runs: dict[str, list[float]] = {mode: [] for mode in modes}
        for _ in range(args.repeats):
            for mode in modes:
                per_frame, floor, utd = measure(args.env, args.warmup, args.frames, threads,
                                                [*MODE_OVERRIDES[mode], *args.overrides])
                runs[mode].append(per_frame)
                print(f"  threads={threads} {mode:8s} {per_frame * 1e3:7.2f} ms/frame "
                      f"({1 / per_frame:6.2f} frames/s); fp32 matmul floor "
                      f"{floor * 1e3:6.2f} ms/update x UTD {utd:g}; ratio "
                      f"{per_frame / (floor * utd):5.2f}", flush=True)
        if args.repeats > 1:
            medians = {mode: statistics.median(ts) for mode, ts in runs.items()}
            for mode, t in medians.items():
                line = (f"  threads={threads} median of {args.repeats} {mode:8s} "
                        f"{t * 1e3:7.2f} ms/frame")
                if mode != "eager" and "eager" in medians:
                    line += f"; eager / {mode} = {medians['eager'] / t:5.2f}"
                print(line)
        if args.torchrl_tqc:
            fps = measure_torchrl_tqc(args.env, args.warmup, args.frames, threads)
            print(f"  threads={threads} TorchRL TQC loop (eager) {1e3 / fps:7.2f} ms/frame "
                  f"({fps:6.2f} frames/s)")


if __name__ == "__main__":
    main()
