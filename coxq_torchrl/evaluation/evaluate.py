"""Evaluate a trained run on its own task: deterministic episodes in parallel processes.

``coxq-eval`` loads a run's newest intact checkpoint (:func:`coxq_torchrl.load_policy`), builds
its task as the run's saved config describes it, and plays ``--episodes`` deterministic
episodes (action ``tanh(μ(s))``) over ``--workers`` processes::

    coxq-eval --run-dir outputs/2026-12-13/10-00-00 --episodes 20 --workers 2
    coxq-eval --run-dir outputs/2026-12-13/10-00-00 --video videos/   # MP4s, rendering tasks
    python -m coxq_torchrl.evaluation.evaluate --help

It prints a table of the mean (and standard deviation) of return, cost and episode length,
next to the run's cost limit D, and for driving tasks the count of each episode outcome
(collision, off-road, off-route, wrong-way, goal, timeout). Worker ``k`` seeds its env with
``seed + k``; its episodes follow one another from that seed, so the result is reproducible
for a given ``(seed, workers, episodes)``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from coxq_torchrl.evaluation.episodes import (
    OUTCOMES,
    episode_outcome,
    episode_row,
    play_episode,
    summarise_episodes,
)
from coxq_torchrl.evaluation.workers import check_counts, run_workers

__all__ = ["evaluate_run", "main", "table"]

log = logging.getLogger("coxq_torchrl.evaluate")


def _run_config(run_dir: str | Path) -> dict[str, Any]:
    from coxq_torchrl.checkpoints.store import latest_checkpoint, load_checkpoint_state

    return load_checkpoint_state(latest_checkpoint(run_dir), keys=("config",))["config"]


def _check_seed(seed: Any) -> None:
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}.")


def _seed_arg(text: str) -> int:
    """argparse type of ``--seed``: an integer >= 0 (argparse names the option)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {value}")
    return value


def _check_writable_dir(path: Path, option: str, *, create: bool) -> None:
    """A ``ValueError`` naming ``option`` unless a file can be created in ``path`` (made
    first with ``create``), so that no evaluation runs only to fail at writing its output."""
    try:
        if create:
            path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as err:
        raise ValueError(
            f"{option}: cannot write to the directory {path}: {err.strerror or err}."
        ) from None


def _check_json_path(path: str | Path) -> None:
    """``--json``'s file must be writable: its directory exists and takes new files."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"--json: {path} is a directory; give a file name, e.g. {path}/eval.json.")
    _check_writable_dir(path.parent, "--json", create=False)


def _worker(job: dict[str, Any]) -> list[dict[str, Any]]:
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from coxq_torchrl.envs import get_task, make_env
    from coxq_torchrl.policy import load_policy

    torch.set_num_threads(1)
    driving = get_task(job["env"]).family == "driving"
    env = make_env(job["env"], seed=job["seed"], **job["kwargs"])
    recorder = None
    if job["video_dir"] is not None:
        from coxq_torchrl.evaluation.video import EpisodeRecorder

        recorder = EpisodeRecorder(env, Path(job["video_dir"]), prefix=f"worker{job['worker']}")
    try:
        policy = load_policy(job["run_dir"])
        episodes = []
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            for episode in range(job["episodes"]):
                nxt = play_episode(env, policy, recorder)
                if recorder is not None:
                    recorder.save(episode)
                row = episode_row(nxt)
                if driving:
                    row["outcome"] = episode_outcome(nxt)
                episodes.append(row)
        return episodes
    finally:
        env.close()


def evaluate_run(
    run_dir: str | Path,
    *,
    episodes: int = 10,
    workers: int = 1,
    seed: int = 0,
    video_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Play ``episodes`` deterministic episodes of a run's policy on its task.

    Returns :func:`summarise_episodes`'s dict plus ``"env"``, ``"episode_cost_limit"`` (D),
    ``"run_dir"`` and ``"wall_s"``.

    Args:
        run_dir: a training run directory (or one of its checkpoint directories).
        episodes: number of episodes, split evenly over the workers.
        workers: processes, one env each (``1`` runs in this process).
        seed: worker ``k`` seeds its env with ``seed + k``.
        video_dir: write one MP4 per episode there (tasks that render only), created if
            needed, with the OpenGL backend that
            :func:`~coxq_torchrl.evaluation.video.choose_gl_backend` finds working (in spawned
            processes, unless ``MUJOCO_GL`` already names it).

    Raises:
        ValueError: a bad count or seed, ``video_dir`` for a task that does not render, or a
            ``video_dir`` that cannot be written to.
        VideoUnavailable: ``video_dir`` given and no OpenGL backend renders here.
        FileNotFoundError, CheckpointError: no usable checkpoint under ``run_dir``.

    Everything that can be checked is checked before the first episode.
    """
    check_counts(episodes=episodes, workers=workers)
    _check_seed(seed)
    cfg = _run_config(run_dir)  # fails fast on a missing or damaged checkpoint
    env, kwargs = cfg["env"]["name"], dict(cfg["env"]["kwargs"])
    environ = None
    if video_dir is not None:
        from coxq_torchrl.evaluation.video import choose_gl_backend, render_kwargs

        kwargs.update(render_kwargs(env))
        _check_writable_dir(Path(video_dir), "--video", create=True)
        backend = choose_gl_backend()
        log.info("--video: rendering with MUJOCO_GL=%s", backend)
        if backend is not None and os.environ.get("MUJOCO_GL") != backend:
            # MuJoCo binds its backend at import (done here already): fresh processes.
            environ = {"MUJOCO_GL": backend}
    job = {"run_dir": str(run_dir), "env": env, "kwargs": kwargs,
           "video_dir": None if video_dir is None else str(video_dir)}
    played, wall_s = run_workers(_worker, job, episodes=episodes, workers=workers, seed=seed,
                                  environ=environ)
    summary = summarise_episodes(played)
    summary.update(env=env, episode_cost_limit=cfg["env"]["episode_cost_limit"],
                   run_dir=str(run_dir), wall_s=wall_s)
    return summary


def table(summary: dict[str, Any]) -> str:
    """The summary as a Markdown table (outcome columns for driving tasks)."""
    cols = ["episodes", "return", "cost (D = {:g})".format(summary["episode_cost_limit"]), "length"]
    vals = [
        str(summary["episodes"]),
        f"{summary['return_mean']:.2f} ± {summary['return_std']:.2f}",
        f"{summary['cost_mean']:.2f} ± {summary['cost_std']:.2f}",
        f"{summary['length_mean']:.1f} ± {summary['length_std']:.1f}",
    ]
    if all(k in summary for k in OUTCOMES):
        cols += list(OUTCOMES)
        vals += [str(summary[k]) for k in OUTCOMES]
    return "\n".join([
        "| " + " | ".join(cols) + " |",
        "|" + "---|" * len(cols),
        "| " + " | ".join(vals) + " |",
    ])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="coxq-eval", description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", required=True, help="a training run directory")
    parser.add_argument("--episodes", type=int, default=10)
    parser.add_argument("--workers", type=int, default=1, help="processes (one env each)")
    parser.add_argument("--seed", type=_seed_arg, default=0,
                        help="worker k seeds its env with seed + k (an integer >= 0)")
    parser.add_argument("--video", default=None, metavar="DIR",
                        help="write one MP4 per episode to DIR (tasks that render; MUJOCO_GL "
                             "unset: egl, else osmesa)")
    parser.add_argument("--json", default=None, help="also write the summary to this file")
    args = parser.parse_args(argv)
    log.propagate = False
    log.setLevel(logging.INFO)
    log.handlers = [logging.StreamHandler(sys.stdout)]
    from coxq_torchrl.checkpoints.store import CheckpointError
    from coxq_torchrl.evaluation.video import VideoUnavailable

    try:
        if args.json:
            _check_json_path(args.json)  # before the evaluation, not after it
        summary = evaluate_run(args.run_dir, episodes=args.episodes, workers=args.workers,
                               seed=args.seed, video_dir=args.video)
    except (ValueError, FileNotFoundError, CheckpointError, ImportError,
            VideoUnavailable) as err:
        raise SystemExit(f"coxq-eval: {err}") from None
    log.info("%s on %s: %d deterministic episodes in %.1f s", args.run_dir, summary["env"],
             summary["episodes"], summary["wall_s"])
    log.info("%s", table(summary))
    if args.json:
        Path(args.json).write_text(json.dumps(summary))


if __name__ == "__main__":
    main()
