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
from torchrl.envs.utils import ExplorationType, set_exploration_type
from toy_run import TOY_RUN, compose_config, run_and_close

import coxq_torchrl
from coxq_torchrl.envs import make_env
from coxq_torchrl.evaluation import video
from coxq_torchrl.evaluation.evaluate import evaluate_run, main, summarise_episodes, table
from coxq_torchrl.trainers import Trainer, builders

REPO = Path(__file__).resolve().parents[1]
TINY = [*TOY_RUN, "frames=120", "eval.every_frames=0", "checkpoint.every_frames=0"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    return run_dir, run_and_close(Trainer(compose_config(*TINY), run_dir)).actor


def _fail_to_build_critics_or_losses(monkeypatch):
    """Every way the package builds a critic or an off-policy loss raises."""
    import sys

    from coxq_torchrl.objectives import CALLoss, SACLagLoss, TQCCostLoss

    for name, module in list(sys.modules.items()):
        if name.startswith("coxq_torchrl") and hasattr(module, "make_quantile_critic"):
            monkeypatch.setattr(module, "make_quantile_critic",
                                lambda *a, **k: pytest.fail("built a critic"))
    for cls in (TQCCostLoss, SACLagLoss, CALLoss):
        monkeypatch.setattr(cls, "__init__", lambda *a, **k: pytest.fail("built a loss"))
    monkeypatch.setattr(builders, "make_loss", lambda *a, **k: pytest.fail("built the loss"))


def test_load_policy_is_the_trained_actor_without_loss_or_critics(run, monkeypatch):
    run_dir, trained = run
    _fail_to_build_critics_or_losses(monkeypatch)
    policy = coxq_torchrl.load_policy(run_dir)
    # The actor's parameters and nothing else: no critic hides inside the policy.
    names = sorted(name for name, _ in policy.named_parameters())
    assert names == sorted(name for name, _ in trained.named_parameters())
    assert sum(p.numel() for p in policy.parameters()) == sum(
        p.numel() for p in trained.parameters())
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


def test_load_policy_decodes_only_the_actor_and_the_config(run, monkeypatch):
    # The critics' weights, the optimisers' moments and the simulator state of state.pt are
    # never decoded (and, memory-mapped, never read from disk).
    from coxq_torchrl.checkpoints import plain_state

    run_dir, _ = run
    decoded = []
    real = plain_state.decode

    def spy(obj, where="state"):
        if where == "state":
            decoded.append(sorted(obj))
        return real(obj, where)

    monkeypatch.setattr(plain_state, "decode", spy)
    coxq_torchrl.load_policy(run_dir)
    assert decoded == [["actor", "config"]]


def test_load_policy_refuses_a_checkpoint_without_an_actor(tmp_path):
    from coxq_torchrl.checkpoints.store import CheckpointError, save_checkpoint

    save_checkpoint(tmp_path, 10, {"config": {"algo": {"hidden": [8]}}, "loss": {}})
    with pytest.raises(CheckpointError, match=r"frames_10: its state.pt holds neither an "
                                              r"'actor' nor a 'nets' entry"):
        coxq_torchrl.load_policy(tmp_path)


def test_load_policy_applies_the_runs_observation_normalisation(tmp_path):
    # The actor was trained on normalised observations: the loaded policy, given the raw
    # observation of a plain make_env env, must act as the trainer's actor on the
    # normalised one, and leave the rollout's observation raw.
    trainer = Trainer(compose_config(*TINY, "env.normalize_observations=true"), tmp_path)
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
    assert summary["env"] == "ToyHazard-v0" and summary["episode_cost_limit"] == 2.0
    assert "collision" not in summary, "outcome counts are for driving tasks only"


def test_table_has_driving_outcomes_only_when_counted():
    plain = summarise_episodes([{"return": 1.0, "cost": 0.0, "length": 5}])
    assert table({**plain, "episode_cost_limit": 2.0}).splitlines()[0] == \
        "| episodes | return | cost (D = 2) | length |"
    driving = summarise_episodes([{"return": 1.0, "cost": 10.0, "length": 5,
                                   "outcome": "collision"}])
    header = table({**driving, "episode_cost_limit": 1.0}).splitlines()[0]
    assert header.endswith("| collision | off_road | off_route | wrong_way | goal | timeout |")
    assert driving["collision"] == 1 and driving["goal"] == 0


def test_cli_with_workers(run, tmp_path):
    run_dir, _ = run
    out = tmp_path / "summary.json"
    proc = subprocess.run(
        [sys.executable, "-m", "coxq_torchrl.evaluation.evaluate", "--run-dir", str(run_dir),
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
            [sys.executable, "-m", "coxq_torchrl.evaluation.evaluate", *args],
            capture_output=True, text=True, timeout=120,
            env=dict(os.environ, PYTHONPATH=str(REPO)))
        assert proc.returncode == 1 and message in proc.stderr, proc.stderr[-2000:]
        assert "Traceback" not in proc.stderr


def test_bad_seed_is_named_by_its_option(run, capsys):
    run_dir, _ = run
    with pytest.raises(SystemExit) as info:
        main(["--run-dir", str(run_dir), "--seed", "-1"])
    assert info.value.code == 2  # argparse's usage error, before anything is loaded
    assert "coxq-eval: error: argument --seed: must be an integer >= 0, got -1" in \
        capsys.readouterr().err
    with pytest.raises(ValueError, match=r"seed must be an integer >= 0, got -1"):
        evaluate_run(run_dir, seed=-1)


@pytest.mark.parametrize("where, message", [
    ("/etc/passwd/x.json",
     "coxq-eval: --json: cannot write to the directory /etc/passwd: Not a directory."),
    ("{tmp}/missing/x.json",
     "coxq-eval: --json: cannot write to the directory {tmp}/missing: No such file or "
     "directory."),
    ("{tmp}", "coxq-eval: --json: {tmp} is a directory; give a file name"),
])
def test_unwritable_json_fails_before_the_evaluation(run, tmp_path, monkeypatch, where,
                                                     message):
    run_dir, _ = run
    monkeypatch.setattr("coxq_torchrl.evaluation.evaluate.run_workers",
                        lambda *a, **k: pytest.fail("the evaluation ran"))
    with pytest.raises(SystemExit) as info:
        main(["--run-dir", str(run_dir), "--json", where.format(tmp=tmp_path)])
    assert str(info.value).startswith(message.format(tmp=tmp_path)), str(info.value)


# ---------------------------------------------------------------------------- video


def _probes(results):
    """A fake probe_gl: backend -> reason (None: renders); records the order of calls."""
    calls = []

    def probe(backend, timeout=120.0):
        calls.append(backend)
        return results[backend]

    return probe, calls


def test_gl_backend_is_egl_then_osmesa_when_mujoco_gl_is_unset(monkeypatch):
    monkeypatch.setattr(video.platform, "system", lambda: "Linux")
    probe, calls = _probes({"egl": "FatalError: no EGL display", "osmesa": None})
    monkeypatch.setattr(video, "probe_gl", probe)
    assert video.choose_gl_backend({}) == "osmesa" and calls == ["egl", "osmesa"]
    probe, calls = _probes({"egl": None, "osmesa": None})
    monkeypatch.setattr(video, "probe_gl", probe)
    assert video.choose_gl_backend({}) == "egl" and calls == ["egl"]


def test_no_working_gl_backend_says_what_to_install(monkeypatch):
    monkeypatch.setattr(video.platform, "system", lambda: "Linux")
    probe, _ = _probes({"egl": "ImportError: libEGL.so.1 not found",
                        "osmesa": "NullFunctionError: OSMesaCreateContextExt"})
    monkeypatch.setattr(video, "probe_gl", probe)
    with pytest.raises(video.VideoUnavailable) as info:
        video.choose_gl_backend({})
    assert str(info.value) == (
        "--video: no offscreen OpenGL backend renders here (MUJOCO_GL=egl: ImportError: "
        "libEGL.so.1 not found; MUJOCO_GL=osmesa: NullFunctionError: OSMesaCreateContextExt); "
        "install one: apt-get install libegl1 (MUJOCO_GL=egl) or apt-get install libosmesa6 "
        "(MUJOCO_GL=osmesa).")


def test_a_requested_gl_backend_is_the_only_one_tried(monkeypatch):
    probe, calls = _probes({"osmesa": "NullFunctionError: OSMesaCreateContextExt"})
    monkeypatch.setattr(video, "probe_gl", probe)
    with pytest.raises(video.VideoUnavailable, match=r"^--video: MUJOCO_GL=osmesa cannot render "
                       r"here \(NullFunctionError: OSMesaCreateContextExt\); install it "
                       r"\(apt-get install libosmesa6\), or unset MUJOCO_GL"):
        video.choose_gl_backend({"MUJOCO_GL": "osmesa"})
    assert calls == ["osmesa"]


def test_probe_reports_why_a_backend_cannot_render():
    # A real child process: MuJoCo itself rejects the value when it is imported.
    assert video.probe_gl("nonsense") == (
        "RuntimeError: invalid value for environment variable MUJOCO_GL: nonsense")


def test_recorder_films_at_most_30_fps_without_shadows():
    kwargs = {"render_mode": "rgb_array", "width": video.VIDEO_SIZE, "height": video.VIDEO_SIZE}
    env = make_env("SafetyHopperVelocity-v1", seed=0, **kwargs)  # steps at 125 Hz
    try:
        rec = video.EpisodeRecorder(env, Path("unused"), prefix="w")
        assert (rec.stride, rec.fps) == (5, 25.0)
        quality = env.base_env._env.unwrapped.model.vis.quality
        assert (quality.shadowsize, quality.offsamples) == (0, 0)
        rendered = []
        rec._gym.render = lambda: rendered.append(rec._steps) or "frame"
        for _ in range(12):
            rec.frame()
        assert rendered == [0, 5, 10] and rec.frames == ["frame"] * 3
    finally:
        env.close()
    cheetah = make_env("SafetyHalfCheetahVelocity-v1", seed=0, **kwargs)  # 20 Hz: every step
    try:
        assert (video.EpisodeRecorder(cheetah, Path("unused"), "w").stride, ) == (1, )
    finally:
        cheetah.close()


needs_moviepy = pytest.mark.skipif(importlib.util.find_spec("moviepy") is None,
                                   reason="--video writes MP4s with moviepy (pip install moviepy)")


@pytest.fixture(scope="module")
def hopper_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("hopper")
    cfg = compose_config(
        "env=SafetyHopperVelocity-v1", "frames=48", "collector.warmup_frames=16",
        "eval.every_frames=0", "algo.num_qvalue_nets=2", "algo.hidden=[16,16]",
        "optim.batch_size=8", "logger.backend=", "progress_bar=false")
    run_and_close(Trainer(cfg, run_dir))
    return run_dir


@needs_moviepy
def test_video_picks_a_gl_backend_without_mujoco_gl(hopper_run, tmp_path):
    # No MUJOCO_GL (gymnasium would try GLFW and fail without a display): coxq-eval probes
    # egl, then osmesa; with neither it stops before any episode, saying what to install.
    working = [b for b in video.GL_BACKENDS if video.probe_gl(b) is None]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO), *sys.path[1:]]))
    env.pop("MUJOCO_GL", None)
    proc = subprocess.run(
        [sys.executable, "-m", "coxq_torchrl.evaluation.evaluate", "--run-dir", str(hopper_run),
         "--episodes", "2", "--video", str(tmp_path / "video")],
        capture_output=True, text=True, timeout=300, env=env)
    if not working:
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
        assert "apt-get install libegl1 (MUJOCO_GL=egl) or apt-get install libosmesa6" in \
            proc.stderr
        assert list((tmp_path / "video").iterdir()) == []
        return
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"--video: rendering with MUJOCO_GL={working[0]}" in proc.stdout
    videos = sorted(p.name for p in (tmp_path / "video").glob("*.mp4"))
    assert videos == ["worker0-episode-0.mp4", "worker0-episode-1.mp4"]
    from moviepy import VideoFileClip

    with VideoFileClip(str(tmp_path / "video" / videos[0])) as clip:
        assert list(clip.size) == [video.VIDEO_SIZE, video.VIDEO_SIZE]
        assert clip.fps == pytest.approx(25.0)  # Hopper's 125 Hz, filmed every 5th step


@needs_moviepy
def test_video_with_a_failing_requested_backend_stops_before_the_evaluation(
        hopper_run, tmp_path, monkeypatch):
    failing = next((b for b in ("osmesa", "glfw", "egl") if video.probe_gl(b) is not None), None)
    if failing is None:
        pytest.skip("osmesa, glfw and egl all render on this machine")
    monkeypatch.setenv("MUJOCO_GL", failing)
    monkeypatch.setattr("coxq_torchrl.evaluation.evaluate.run_workers",
                        lambda *a, **k: pytest.fail("the evaluation ran"))
    with pytest.raises(SystemExit) as info:
        main(["--run-dir", str(hopper_run), "--video", str(tmp_path / "video")])
    assert str(info.value).startswith(f"coxq-eval: --video: MUJOCO_GL={failing} cannot render "
                                      "here ("), str(info.value)
    assert "\n" not in str(info.value)


@needs_moviepy
def test_unwritable_video_dir_fails_before_the_evaluation(hopper_run, tmp_path, monkeypatch):
    (tmp_path / "a_file").write_text("")
    monkeypatch.setattr("coxq_torchrl.evaluation.evaluate.run_workers",
                        lambda *a, **k: pytest.fail("the evaluation ran"))
    with pytest.raises(SystemExit) as info:
        main(["--run-dir", str(hopper_run), "--video", str(tmp_path / "a_file" / "video")])
    assert str(info.value) == (f"coxq-eval: --video: cannot write to the directory "
                               f"{tmp_path / 'a_file' / 'video'}: Not a directory.")
