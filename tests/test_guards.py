"""Divergence guards: a non-finite env output, loss term or gradient stops training loudly,
naming what, where and the last good checkpoint; never a silent NaN agent."""

import math
import os
import subprocess
import sys
from pathlib import Path

import faulty_envs
import pytest
import torch
from tensordict import TensorDict
from toy_run import CHECKPOINTED_RUN, compose_config

from coxq_torchrl.envs import make_env
from coxq_torchrl.trainers import Trainer, builders, validate_config
from coxq_torchrl.trainers.guards import TrainingDiverged, check_update
from coxq_torchrl.transforms import NonFiniteSignalError

REPO = Path(__file__).resolve().parents[1]
# The checkpointed toy run on the faulty copy of the toy task (faulty only when told).
TINY = [*CHECKPOINTED_RUN, f"env.name={faulty_envs.NAME}"]


def cfg(*extra):
    return compose_config(*TINY, *extra)


@pytest.mark.parametrize("key, kind", [("reward", "reward"), ("cost", "cost"),
                                       ("observation", "observation")])
def test_env_layer_names_key_env_index_and_episode_step(key, kind):
    env = make_env(faulty_envs.NAME, num_envs=3, seed=0, fault_key=key, fault_step=5,
                   fault_env=2)
    with pytest.raises(NonFiniteSignalError,
                       match=rf"non-finite {kind} '{key}' \(nan\) in the step output at env "
                             r"index 2, episode step 5"):
        env.rollout(10)


def test_inf_cost_is_caught_too():
    env = make_env(faulty_envs.NAME, seed=0, fault_key="cost", fault_step=3,
                   fault_value=math.inf)
    with pytest.raises(NonFiniteSignalError, match=r"non-finite cost 'cost' \(inf\)"):
        env.rollout(5)


def test_nan_reward_stops_training_with_frame_and_last_checkpoint(tmp_path):
    # fault at the 60th env step of the 2-env batch, env 1: frames 119 (env 0) and 120 (env 1).
    trainer = Trainer(cfg("+env.kwargs.fault_key=reward", "+env.kwargs.fault_step=60",
                          "+env.kwargs.fault_env=1"), tmp_path)
    try:
        with pytest.raises(TrainingDiverged) as info:
            trainer.run()
    finally:
        trainer.close()
    msg = str(info.value)
    assert "non-finite reward 'reward' (nan)" in msg and "env index 1" in msg
    assert "at frame 120" in msg
    assert f"the last good checkpoint is {tmp_path / 'checkpoints' / 'frames_80'}" in msg
    # Nothing after the fault was trained or saved: every parameter is finite.
    assert all(torch.isfinite(p).all() for p in trainer.loss.parameters())
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("frames_*")) == ["frames_80"]


def test_nan_loss_term_is_named_and_not_applied():
    out = TensorDict({"loss_actor": torch.tensor(0.5), "loss_cost_qvalue": torch.tensor(math.inf)})
    with pytest.raises(TrainingDiverged, match=r"loss term 'loss_cost_qvalue' is inf at frame "
                                               r"300 \(update 12\).*no checkpoint was written"):
        check_update(out, {}, frame=300, update=11, last_checkpoint=None)


def test_nan_gradient_is_named_by_its_parameter_group(tmp_path):
    w = torch.nn.Parameter(torch.ones(3))
    w.grad = torch.tensor([0.0, math.nan, 1.0])
    opts = {"critic": torch.optim.Adam([w])}
    out = TensorDict({"loss_qvalue": torch.tensor(1.0)})
    with pytest.raises(TrainingDiverged, match=r"gradient of the 'critic' parameters is not "
                                               rf"finite at frame 7 .*{tmp_path}"):
        check_update(out, opts, frame=7, update=0, last_checkpoint=tmp_path)
    assert torch.equal(w.detach(), torch.ones(3)), "the bad step was not applied"


def test_nan_loss_inside_training_stops_it(tmp_path, monkeypatch):
    trainer = Trainer(cfg("+env.kwargs.fault_step=100000"), tmp_path)
    real = trainer._grad_step
    calls = []

    def poisoned(batch):
        out = real(batch)
        calls.append(1)
        if len(calls) == 5:
            out.set("loss_qvalue", torch.tensor(math.nan))
        return out

    trainer._grad_step = poisoned
    try:
        with pytest.raises(TrainingDiverged, match=r"loss term 'loss_qvalue' is nan at frame "
                                                   r"44 \(update 5\)"):
            trainer.run()
    finally:
        trainer.close()


def test_diverged_script_exits_non_zero_without_traceback(tmp_path):
    code = (
        "import runpy, sys; sys.path.insert(0, {tests!r}); import faulty_envs; "
        "sys.argv = ['train_coxq.py', *{args!r}]; runpy.run_path({script!r}, run_name='__main__')"
    ).format(tests=str(REPO / "tests"), script=str(REPO / "train_coxq.py"), args=[
        *TINY, "+env.kwargs.fault_key=cost", "+env.kwargs.fault_step=30",
        f"hydra.run.dir={tmp_path}"])
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(REPO)))
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert "training diverged: non-finite cost 'cost' (nan)" in proc.stderr
    assert "at frame 59" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_validation_accepts_a_task_registered_after_import():
    assert validate_config(cfg())["env"]["name"] == faulty_envs.NAME


def test_nan_in_the_evaluation_env_names_the_evaluation_key_and_frame(tmp_path, monkeypatch):
    # Training runs on the plain toy; only the evaluation env (2 copies, 50 steps per
    # evaluation) gets the fault, at its 70th step: evaluation 2 (frame 80), env 1, step 20.
    real = builders.make_eval_env

    def faulty_eval_env(c):
        env = {**c["env"], "name": faulty_envs.NAME,
               "kwargs": {"fault_key": "cost", "fault_step": 70, "fault_env": 1}}
        return real({**c, "env": env})

    monkeypatch.setattr(builders, "make_eval_env", faulty_eval_env)
    trainer = Trainer(compose_config(*CHECKPOINTED_RUN, "eval.every_frames=40", "eval.episodes=2",
                                     "checkpoint.every_frames=40"), tmp_path)
    try:
        with pytest.raises(TrainingDiverged) as info:
            trainer.run()
    finally:
        trainer.close()
    assert str(info.value) == (
        "non-finite cost 'cost' (nan) in the step output at env index 1, episode step 20: the "
        "environment diverged or emitted an invalid value (evaluation 2 at frame 80, in the "
        "evaluation env: env index 1 is its episode 2); training stopped, the last good "
        f"checkpoint is {tmp_path / 'checkpoints' / 'frames_40'}."
    )
    assert trainer.evals == 1 and trainer.frames == 80
    assert sorted(p.name for p in (tmp_path / "checkpoints").glob("frames_*")) == ["frames_40"]
