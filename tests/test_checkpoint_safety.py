"""Checkpoints against a damaged copy, a full disk and a planted object: pruning removes the
damaged checkpoint (checksums, not sizes); a failed write says "no space left on device" with
the path, removes its temporary directory and keeps the last checkpoint; a run directory that
cannot be created stops in one line; ``state.pt`` is read weights-only, so loading a policy,
evaluating or resuming never runs code from it."""

import errno
import os
import pickle
import shutil
import subprocess
import sys
import time
from collections import namedtuple
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from toy_run import CHECKPOINTED_RUN, compose_config, copy_run

from coxq_torchrl.checkpoints import store as ckpt_mod
from coxq_torchrl.checkpoints.plain_state import decode, encode
from coxq_torchrl.checkpoints.store import (
    CheckpointWriteError,
    UnsafeCheckpointError,
    _write_manifest,
    latest_checkpoint,
    save_checkpoint,
    verify_checkpoint,
)
from coxq_torchrl.trainers import Trainer

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "train_coxq.py"
cfg = partial(compose_config, *CHECKPOINTED_RUN)


def _ckpts(run: Path) -> list[str]:
    return sorted(p.name for p in (run / "checkpoints").glob("frames_*"))


# ------------------------------------------------------------------ A: pruning by checksums
def test_pruning_after_a_fallback_keeps_the_intact_checkpoint(checkpointed_run, tmp_path, caplog):
    run = copy_run(checkpointed_run, tmp_path)
    newest = run / "checkpoints" / "frames_200"
    memmap = max((newest / "replay").rglob("*.memmap"), key=lambda p: p.stat().st_size)
    data = bytearray(memmap.read_bytes())
    data[len(data) // 3] ^= 0x01  # one flipped bit: the same size, another checksum
    memmap.write_bytes(bytes(data))
    assert memmap.stat().st_size == len(data)
    rel = memmap.relative_to(newest)
    assert verify_checkpoint(newest) == f"{rel} does not match its checksum"

    resumed = Trainer(cfg(f"checkpoint.resume={run}", "frames=240"), tmp_path / "unused")
    try:
        assert resumed.frames == 160  # fell back past the damaged frames_200
        with caplog.at_level("WARNING"):
            resumed.run()
    finally:
        resumed.close()
    # The save at 240 removed the damaged frames_200, not the intact frames_160.
    assert _ckpts(run) == ["frames_160", "frames_240"]
    assert all(verify_checkpoint(run / "checkpoints" / k) is None for k in _ckpts(run))
    assert f"removing damaged checkpoint {newest}: {rel} does not match its checksum" \
        in caplog.text


def test_pruning_with_keep_one_keeps_only_the_new_checkpoint(tmp_path):
    for frames in (10, 20, 30):
        save_checkpoint(tmp_path, frames, {"frames": frames}, keep=1)
    assert _ckpts(tmp_path) == ["frames_30"]


# ------------------------------------------------------------------ B: a full disk
def _short_write(exc):
    """A torch.save that writes part of the file, then fails as a full disk does."""
    real = torch.save

    def save(obj, f, *args, **kwargs):
        real(obj, f, *args, **kwargs)
        Path(f).write_bytes(Path(f).read_bytes()[:100])
        raise exc

    return save


def _first_checkpoint(tmp_path) -> Path:
    first = save_checkpoint(tmp_path, 10, {"frames": 10, "w": torch.arange(4.0)})
    assert verify_checkpoint(first) is None
    return first


def _assert_previous_kept(tmp_path, first):
    root = tmp_path / "checkpoints"
    assert not (root / ".tmp_frames_20").exists(), "the partial checkpoint was left behind"
    assert not (root / "frames_20").exists()
    assert (root / "latest").read_text().strip() == "frames_10"
    assert verify_checkpoint(first) is None
    assert latest_checkpoint(tmp_path) == first


def test_enospc_says_no_space_left_with_the_path(tmp_path, monkeypatch):
    first = _first_checkpoint(tmp_path)
    root = tmp_path / "checkpoints"
    monkeypatch.setattr(torch, "save", _short_write(OSError(errno.ENOSPC, "No space left")))
    with pytest.raises(CheckpointWriteError) as err:
        save_checkpoint(tmp_path, 20, {"frames": 20, "w": torch.arange(4.0)})
    msg = str(err.value)
    assert msg.startswith(f"no space left on device: cannot write checkpoint frames_20 under "
                          f"{root} (")
    assert f"removed the partial {root / '.tmp_frames_20'}; the last checkpoint stays " \
           f"{first}." in msg
    assert "unexpected pos" not in msg
    _assert_previous_kept(tmp_path, first)


def _disk_filling_up(monkeypatch, free_after: int):
    """shutil.disk_usage: room at the pre-write check, ``free_after`` bytes once writing."""
    real, calls = shutil.disk_usage, []
    usage = namedtuple("usage", "total used free")

    def disk_usage(path):
        calls.append(path)
        total = real(path).total
        return usage(total, 0, total if len(calls) == 1 else free_after)

    monkeypatch.setattr(ckpt_mod.shutil, "disk_usage", disk_usage)
    return calls


def test_torch_short_write_on_a_full_disk_says_no_space_left(tmp_path, monkeypatch):
    first = _first_checkpoint(tmp_path)
    calls = _disk_filling_up(monkeypatch, free_after=4096)
    pos = RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 48448 vs "
                       "48352")
    monkeypatch.setattr(torch, "save", _short_write(pos))
    with pytest.raises(CheckpointWriteError, match=r"^no space left on device: cannot write "
                       r"checkpoint frames_20 under .*checkpoints \(\[enforce fail"):
        save_checkpoint(tmp_path, 20, {"frames": 20})
    assert len(calls) == 2, "the file system was asked after the failed write"
    _assert_previous_kept(tmp_path, first)


def test_torch_write_error_with_room_on_disk_is_not_called_a_full_disk(tmp_path, monkeypatch):
    first = _first_checkpoint(tmp_path)
    _disk_filling_up(monkeypatch, free_after=10 << 30)
    monkeypatch.setattr(torch, "save", _short_write(RuntimeError("unexpected pos 1 vs 2")))
    with pytest.raises(CheckpointWriteError) as err:
        save_checkpoint(tmp_path, 20, {"frames": 20})
    assert str(err.value).startswith(
        f"cannot write checkpoint frames_20 under {tmp_path / 'checkpoints'}: RuntimeError: "
        f"unexpected pos 1 vs 2; removed the partial")
    _assert_previous_kept(tmp_path, first)


def test_too_little_room_for_the_replay_buffer_fails_before_writing(tmp_path, monkeypatch):
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    first = _first_checkpoint(tmp_path)
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
    # The storage holds all 100 rows: "obs" (25 float32) and the buffer's "index" (int64).
    replay.extend(TensorDict({"obs": torch.zeros(10, 25)}, batch_size=[10]))
    dumped = []
    monkeypatch.setattr(replay, "dumps", lambda path: dumped.append(path))
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(ckpt_mod.shutil, "disk_usage", lambda path: usage(1 << 40, 0, 9000))
    with pytest.raises(CheckpointWriteError, match=r"no space left on device: .*\(\[Errno "
                       rf"{errno.ENOSPC}\] 10800 bytes needed, 9000 free"):
        save_checkpoint(tmp_path, 20, {"frames": 20}, replay)
    assert dumped == [], "the memory-mapped write was attempted"
    _assert_previous_kept(tmp_path, first)


def _script(args, cwd, *, prelude="", timeout=120):
    code = f"import sys\n{prelude}\nfrom coxq_torchrl.train import main\nsys.argv = " \
           f"['train_coxq.py', *{args!r}]\nmain()\n"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ, PYTHONPATH=str(REPO)))


def test_train_script_on_a_full_disk_exits_with_one_line(tmp_path):
    run = tmp_path / "run"
    # The first checkpoint (80 frames) is written, the final one (120) meets a full disk.
    prelude = (
        "import errno, torch\n"
        "real, calls = torch.save, []\n"
        "def save(obj, f, *a, **k):\n"
        "    calls.append(f)\n"
        "    if len(calls) > 1:\n"
        "        raise OSError(errno.ENOSPC, 'No space left on device', str(f))\n"
        "    return real(obj, f, *a, **k)\n"
        "torch.save = save\n"
    )
    proc = _script([*CHECKPOINTED_RUN, "frames=120", f"hydra.run.dir={run}"], tmp_path,
                   prelude=prelude)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr
    root = run / "checkpoints"
    assert proc.stderr.strip().splitlines()[-1].startswith(
        f"checkpoint not written: no space left on device: cannot write checkpoint frames_120 "
        f"under {root} ")
    assert f"the last checkpoint stays {root / 'frames_80'}" in proc.stderr
    assert _ckpts(run) == ["frames_80"] and not (root / ".tmp_frames_120").exists()
    assert latest_checkpoint(run) == root / "frames_80"


def test_run_dir_that_cannot_be_created_is_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    start = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "env=ToyHazard-v0", f"hydra.run.dir={blocker}/x"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 1
    assert proc.stderr.strip() == (f"cannot create the run directory {blocker}/x "
                                   f"(hydra.run.dir): {blocker} is not a directory.")
    assert time.perf_counter() - start < 60, "nothing past the check ran"
    assert not (tmp_path / "outputs").exists()


def test_run_dir_problem():
    from coxq_torchrl.configs.run_dir_check import run_dir_problem

    assert run_dir_problem("/etc/passwd/x") == "/etc/passwd is not a directory"
    assert run_dir_problem("/etc/passwd/x/y") == "/etc/passwd is not a directory"
    assert run_dir_problem(Path.cwd() / "not" / "yet") is None


# ------------------------------------------------------------------ C: no code from a run dir
class Planted:
    """Unpickled, creates ``marker``: what a shared run dir could hide in its state.pt."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(run, tmp_path) -> tuple[Path, Path, Path]:
    """A copy of ``run`` whose newest state.pt holds a Planted, its manifest made to match."""
    run = copy_run(run, tmp_path)
    marker = tmp_path / "code_ran"
    ckpt = run / "checkpoints" / "frames_200"
    state = torch.load(ckpt / "state.pt", weights_only=True)
    state["actor"]["obs_norm"] = Planted(marker)
    torch.save(state, ckpt / "state.pt")
    _write_manifest(ckpt)
    assert verify_checkpoint(ckpt) is None
    return run, ckpt / "state.pt", marker


def _refusal(path: Path) -> str:
    return (f"{path} holds objects other than tensors and plain data (io.open); it is "
            f"not loaded, because unpickling them could run code from the file.")


def test_load_policy_never_runs_code_from_the_checkpoint(checkpointed_run, tmp_path):
    from coxq_torchrl import load_policy

    run, state_pt, marker = _plant(checkpointed_run, tmp_path)
    with pytest.raises(UnsafeCheckpointError) as err:
        load_policy(run)
    assert str(err.value).startswith(_refusal(state_pt))
    assert not marker.exists()


def test_coxq_eval_never_runs_code_from_the_checkpoint(checkpointed_run, tmp_path):
    from coxq_torchrl.evaluation.evaluate import main

    run, state_pt, marker = _plant(checkpointed_run, tmp_path)
    with pytest.raises(SystemExit) as err:
        main(["--run-dir", str(run), "--episodes", "1"])
    assert str(err.value.code).startswith("coxq-eval: " + _refusal(state_pt))
    assert not marker.exists()


def test_resume_never_runs_code_from_state_pt(checkpointed_run, tmp_path):
    from coxq_torchrl.trainers.on_policy import make_trainer

    run, state_pt, marker = _plant(checkpointed_run, tmp_path)
    with pytest.raises(UnsafeCheckpointError, match="holds objects other than tensors"):
        make_trainer(cfg(f"checkpoint.resume={run}", "frames=240"), tmp_path / "unused")
    with pytest.raises(UnsafeCheckpointError) as err:
        Trainer(cfg(f"checkpoint.resume={run}", "frames=240"), tmp_path / "unused")
    assert str(err.value).startswith(_refusal(state_pt))
    assert not marker.exists()


def test_policy_and_eval_never_read_the_replay_buffer(checkpointed_run, tmp_path):
    """TorchRL unpickles its own replay metadata on resume (resuming trusts the run dir); a
    policy and an evaluation read state.pt alone."""
    from coxq_torchrl import load_policy
    from coxq_torchrl.evaluation.evaluate import evaluate_run

    run = copy_run(checkpointed_run, tmp_path)
    marker = tmp_path / "code_ran"
    ckpt = run / "checkpoints" / "frames_200"
    for pkl in (ckpt / "replay").rglob("*.pkl"):
        pkl.write_bytes(pickle.dumps(Planted(marker)))
    _write_manifest(ckpt)
    load_policy(run)
    summary = evaluate_run(run, episodes=1)
    assert summary["episodes"] == 1
    assert not marker.exists()


def test_state_pt_holds_tensors_and_plain_data_only(checkpointed_run):
    state_pt = checkpointed_run / "checkpoints" / "frames_200" / "state.pt"
    assert torch.serialization.get_unsafe_globals_in_checkpoint(state_pt) == []


def test_plain_state_round_trip_is_exact():
    import mujoco
    from torchrl.data import Bounded

    model = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>")
    physics = mujoco.MjData(model)
    for _ in range(3):
        mujoco.mj_step(model, physics)
    rng = np.random.RandomState(3).get_state()
    spec = Bounded(-torch.ones(2), torch.ones(2), shape=(2,))
    carrier = TensorDict({"obs": torch.randn(2, 3), "next": {"r": torch.ones(2, 1)}}, [2])
    state = {"rng": rng, "spec": spec, "carrier": carrier, "mj": physics,
             "x": np.float32(0.25), "arr": np.arange(6.0).reshape(2, 3)[:, ::2], "n": 2**100}
    buffer = __import__("io").BytesIO()
    torch.save(encode(state), buffer)
    buffer.seek(0)
    out = decode(torch.load(buffer, weights_only=True))
    assert out["rng"][0] == "MT19937" and out["rng"][2:] == rng[2:]
    assert out["rng"][1].dtype == np.uint32 and np.array_equal(out["rng"][1], rng[1])
    assert out["spec"] == spec
    assert (out["carrier"] == carrier).all() and out["carrier"].batch_size == (2,)
    assert out["mj"].time == physics.time and np.array_equal(out["mj"].qpos, physics.qpos)
    assert np.array_equal(out["mj"].qacc_warmstart, physics.qacc_warmstart)
    assert out["x"] == np.float32(0.25) and out["x"].dtype == np.float32
    assert out["arr"].tolist() == [[0.0, 2.0], [3.0, 5.0]] and out["n"] == 2**100


def test_a_value_a_checkpoint_cannot_hold_is_refused_on_save(tmp_path):
    with pytest.raises(TypeError, match=r"^state.env_state.task is a builtins.set, which a "
                                        r"checkpoint cannot hold"):
        save_checkpoint(tmp_path, 10, {"env_state": {"task": {1, 2}}})
    assert not (tmp_path / "checkpoints").exists(), "nothing was written"


@pytest.mark.parametrize("name", ["SafetyCarButton1-v0", "SafetyHopperVelocity-v1"])
def test_mujoco_env_state_resumes_exactly_through_a_checkpoint(tmp_path, name):
    """MuJoCo's MjData and the navigation tasks' NumPy episode state, written to state.pt and
    read weights-only, put a fresh env back mid-episode: the same steps follow."""
    from coxq_torchrl.checkpoints.store import load_checkpoint_state
    from coxq_torchrl.envs import make_env
    from coxq_torchrl.envs.state import get_env_state, set_env_state

    env, fresh = make_env(name, seed=0), make_env(name, seed=1)
    try:
        torch.manual_seed(0)
        td = env.reset()
        for _ in range(20):
            td = env.step(td.set("action", env.action_spec.rand()))["next"]
        saved = save_checkpoint(tmp_path, 20, {"env_state": get_env_state(env)})
        state_pt = saved / "state.pt"
        assert torch.serialization.get_unsafe_globals_in_checkpoint(state_pt) == []
        actions = [env.action_spec.rand() for _ in range(30)]

        def play(e):
            out, cur = [], td.clone()
            for a in actions:
                cur = e.step(cur.set("action", a))["next"]
                out.append(cur.select("observation", "reward", "cost").clone())
            return torch.stack(out)

        expected = play(env)
        fresh.reset()
        set_env_state(fresh, load_checkpoint_state(saved)["env_state"])
        assert (play(fresh) == expected).all()
    finally:
        env.close()
        fresh.close()
