"""The env-throughput figure the env benchmarks share (imported by the scripts beside it)."""

from __future__ import annotations

import statistics
import time

from torchrl.envs import EnvBase


def steps_per_second(env: EnvBase, batch: int, steps: int, rounds: int) -> float:
    """Median env steps/s of ``rounds`` timed rollouts of ``steps`` steps (random actions).

    Each round is ``env.rollout(steps, break_when_any_done=False)``, timed after one untimed
    rollout (caches, allocator); the figure is ``batch * steps / seconds``.
    """
    env.rollout(steps, break_when_any_done=False)
    rates = []
    for _ in range(rounds):
        start = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        rates.append(batch * steps / (time.perf_counter() - start))
    return statistics.median(rates)
