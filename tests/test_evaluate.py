"""load_policy (the actor alone, from a run dir) and coxq-eval (any task, N deterministic
episodes, a table of return, cost and length)."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from torchrl.envs.utils import ExplorationType, set_exploration_type

import coxq_torchrl
from coxq_torchrl.envs import make_env
from coxq_torchrl.trainers import Trainer, builders
from coxq_torchrl.trainers.evaluate import evaluate_run, summarise_episodes, table

REPO = Path(__file__).resolve().parents[1]
TINY = [
    "env=ToyHazard-v0", "frames=120", "collector.warmup_frames=40", "collector.num_envs=2",
    "collector.frames_per_batch=2", "eval.every_frames=0", "checkpoint.every_frames=0",
    "algo.hidden=[16,16]", "algo.num_qvalue_nets=2", "optim.batch_size=16",
    "progress_bar=false", "logger.backend=",
]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        cfg = compose("config", TINY)
    trainer = Trainer(cfg, run_dir)
    try:
        trainer.run()
    finally:
        trainer.close()
    return run_dir, trainer.actor


def test_load_policy_is_the_trained_actor_without_loss_or_critics(run, monkeypatch):
    run_dir, trained = run
    monkeypatch.setattr(builders, "make_loss", lambda *a, **k: pytest.fail("built the loss"))
    policy = coxq_torchrl.load_policy(run_dir)
    env = make_env("ToyHazard-v0", seed=3)
    td = env.reset()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = trained(td.clone())["action"]
    # Deterministic without being asked: the mean action, twice the same.
    assert torch.equal(policy(td.clone())["action"], expected)
    assert torch.equal(policy(td.clone())["action"], expected)
    rollout = env.rollout(50, policy)
    assert rollout["next", "episode_reward"].shape == (50, 1)
    assert not any(p.requires_grad for p in policy.parameters())


def test_load_policy_applies_the_runs_observation_normalisation(tmp_path):
    # The actor was trained on normalised observations: the loaded policy, given the raw
    # observation of a plain make_env env, must act as the trainer's actor on the
    # normalised one, and leave the rollout's observation raw.
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        cfg = compose("config", [*TINY, "env.normalize_observations=true"])
    trainer = Trainer(cfg, tmp_path)
    try:
        trainer.run()
        norm = builders.find_observation_norm(trainer.train_env)
        loc = norm.loc["observation"].clone()
        scale = norm.scale["observation"].clone()
    finally:
        trainer.close()
    assert not torch.allclose(loc, torch.zeros_like(loc))  # statistics were really collected
    policy = coxq_torchrl.load_policy(tmp_path)
    td = make_env("ToyHazard-v0", seed=3).reset()
    raw = td["observation"].clone()
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = trainer.actor(td.clone().set("observation", (raw - loc) / scale))["action"]
    out = policy(td)
    torch.testing.assert_close(out["action"], expected)
    assert torch.equal(out["observation"], raw)


def test_evaluate_run_matches_direct_rollouts(run):
    run_dir, _ = run
    summary = evaluate_run(run_dir, episodes=3, seed=5)
    policy = coxq_torchrl.load_policy(run_dir)
    env = make_env("ToyHazard-v0", seed=5)
    returns, costs = [], []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(3):
            td = env.rollout(50, policy)
            returns.append(td["next", "episode_reward"][-1].item())
            costs.append(td["next", "episode_cost"][-1].item())
    assert summary["episodes"] == 3 and summary["length_mean"] == 50
    assert summary["return_mean"] == pytest.approx(sum(returns) / 3)
    assert summary["cost_mean"] == pytest.approx(sum(costs) / 3)
    assert summary["env"] == "ToyHazard-v0" and summary["cost_limit"] == 2.0
    assert "collision" not in summary, "outcome counts are for driving tasks only"


def test_table_has_driving_outcomes_only_when_counted():
    plain = summarise_episodes([{"return": 1.0, "cost": 0.0, "length": 5}])
    assert table({**plain, "cost_limit": 2.0}).splitlines()[0] == \
        "| episodes | return | cost (D = 2) | length |"
    driving = summarise_episodes([{"return": 1.0, "cost": 10.0, "length": 5,
                                   "outcome": "collision"}])
    header = table({**driving, "cost_limit": 1.0}).splitlines()[0]
    assert header.endswith("| collision | off_road | off_route | wrong_way | goal | timeout |")
    assert driving["collision"] == 1 and driving["goal"] == 0


def test_cli_with_workers(run, tmp_path):
    run_dir, _ = run
    out = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "coxq_torchrl.trainers.evaluate", "--run-dir", str(run_dir),
         "--episodes", "4", "--workers", "2", "--json", str(out)],
        capture_output=True, text=True, timeout=180, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "| episodes | return | cost (D = 2) | length |" in proc.stdout
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 4 and summary["length_mean"] == 50


def test_cli_errors_are_one_line(run, tmp_path):
    run_dir, _ = run
    for args, message in [
        (["--run-dir", str(tmp_path)], "coxq-eval: no checkpoint found in"),
        (["--run-dir", str(run_dir), "--video", str(tmp_path)],
         "coxq-eval: --video: ToyHazard-v0 (toy family) does not render"),
        (["--run-dir", str(run_dir), "--episodes", "0"], "coxq-eval: episodes must be"),
    ]:
        proc = subprocess.run(
            [sys.executable, "-m", "coxq_torchrl.trainers.evaluate", *args],
            capture_output=True, text=True, timeout=120,
            env=dict(os.environ, PYTHONPATH=str(REPO)))
        assert proc.returncode == 1 and message in proc.stderr, proc.stderr[-2000:]
        assert "Traceback" not in proc.stderr


@pytest.mark.skipif(importlib.util.find_spec("moviepy") is None,
                    reason="--video writes MP4s with moviepy (pip install moviepy)")
def test_video_of_a_rendering_task(tmp_path):
    run_dir = tmp_path / "hopper"
    with initialize_config_dir(str(REPO / "coxq_torchrl" / "configs"), version_base="1.3"):
        cfg = compose("config", [
            "env=SafetyHopperVelocity-v1", "frames=48", "collector.warmup_frames=16",
            "eval.every_frames=0", "algo.num_qvalue_nets=2", "algo.hidden=[16,16]",
            "optim.batch_size=8", "logger.backend=", "progress_bar=false"])
    trainer = Trainer(cfg, run_dir)
    try:
        trainer.run()
    finally:
        trainer.close()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), *sys.path[1:]]))
    env.setdefault("MUJOCO_GL", "egl")
    proc = subprocess.run(
        [sys.executable, "-m", "coxq_torchrl.trainers.evaluate", "--run-dir", str(run_dir),
         "--episodes", "2", "--video", str(tmp_path / "video")],
        capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    videos = sorted(p.name for p in (tmp_path / "video").glob("*.mp4"))
    assert videos == ["worker0-episode-0.mp4", "worker0-episode-1.mp4"]
    assert all((tmp_path / "video" / v).stat().st_size > 1000 for v in videos)
