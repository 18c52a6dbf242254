"""Episodes split over processes, one env each, for ``coxq-eval`` and ``coxq-eval-driving``.

Worker ``k`` of a job seeds its env with ``seed + k`` and plays its share of the episodes one
after another from that seed, so a result is reproducible for a given
``(seed, workers, episodes)``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

__all__ = ["check_counts", "run_workers"]


def check_counts(**counts: Any) -> None:
    """A ``ValueError`` naming the first count that is not an integer ``>= 1``."""
    for key, value in counts.items():
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{key} must be an integer >= 1, got {value!r}.")


@contextmanager
def _environ(values: dict[str, str]) -> Iterator[None]:
    """Set environment variables for the block (what spawned processes inherit)."""
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def run_workers(
    worker: Callable[[dict[str, Any]], list[dict[str, Any]]],
    job: dict[str, Any],
    *,
    episodes: int,
    workers: int,
    seed: int,
    environ: dict[str, str] | None = None,
) -> tuple[list[dict[str, Any]], float]:
    """Split ``episodes`` over ``workers`` jobs and run them; ``(episodes, wall seconds)``.

    Worker ``k`` gets ``job`` with ``"seed": seed + k``, ``"episodes"`` its share and
    ``"worker": k``; one worker runs in this process, more in spawned processes (each builds
    its env from a clean interpreter). With ``environ`` every worker is a spawned process
    started with these environment variables (``MUJOCO_GL`` must be set before MuJoCo is
    imported, and this process has imported it). The episodes come back in worker order.
    """
    workers = min(workers, episodes)
    shares = [episodes // workers + (k < episodes % workers) for k in range(workers)]
    jobs = [
        {**job, "seed": seed + k, "episodes": n, "worker": k} for k, n in enumerate(shares)
    ]
    start = time.perf_counter()
    if workers == 1 and environ is None:
        results = [worker(jobs[0])]
    else:
        with _environ(environ or {}), mp.get_context("spawn").Pool(workers) as pool:
            results = pool.map(worker, jobs)
    return [e for r in results for e in r], time.perf_counter() - start
