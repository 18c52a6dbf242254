"""The SMARTS driving tasks end to end (needs the optional extra ``coxq-torchrl[driving]``).

Skipped without SMARTS. Each env starts a SUMO process; the first use of a scenario with given
traffic parameters builds it into the cache (~20 s each on a loaded 2-core machine).
Run with ``make test-driving`` (or ``pytest -m driving tests/test_driving_env.py``).
"""

import time

import numpy as np
import pytest
import torch

pytest.importorskip(
    "smarts", reason="SMARTS not installed: pip install 'coxq-torchrl[driving]' to run these"
)
psutil = pytest.importorskip("psutil")

from torchrl.envs.utils import check_env_specs  # noqa: E402

from coxq_torchrl.envs import make_env  # noqa: E402
from coxq_torchrl.envs.driving import DRIVING_TASKS  # noqa: E402
from coxq_torchrl.envs.driving.env import EVENT_FLAGS, OBS_DIM  # noqa: E402
from coxq_torchrl.envs.driving.scripted import route_following_action  # noqa: E402

pytestmark = pytest.mark.driving


def _sumo_children() -> list:
    return [p for p in psutil.Process().children(recursive=True) if "sumo" in p.name()]


def _drive(env, policy, max_steps=300):
    """Step the TorchRL env from a reset until done; returns the stacked step outputs."""
    td = env.reset()
    steps = []
    for _ in range(max_steps):
        action = torch.as_tensor(policy(td["observation"].numpy()), dtype=torch.float32)
        td = env.step(td.set("action", action))
        steps.append(td["next"].clone())
        if td["next", "done"].item():
            break
        td = td["next"]
    return torch.stack(steps)


@pytest.mark.parametrize("name", sorted(DRIVING_TASKS))
def test_spec_check(name):
    env = make_env(name, seed=0)
    try:
        check_env_specs(env)
        assert env.observation_spec["observation"].shape == (OBS_DIM,)
        assert env.action_spec.shape == (2,)
        td = env.rollout(5)
        for flag in EVENT_FLAGS:
            assert td["next", flag].dtype == torch.bool
            assert td["next", flag].shape == td["next", "done"].shape
        assert td["next", "cost"].dtype == torch.float32
        assert td["next", "cost"].shape == td["next", "reward"].shape
    finally:
        env.close()


def test_drive_into_slow_leader_collides():
    env = make_env("SmartsOvertaking-v0", seed=0, traffic_rate=0.0)
    try:
        out = _drive(env, lambda obs: np.array([1.0, 0.0]))  # full speed, straight on
    finally:
        env.close()
    assert out[-1]["collision"].item()
    assert out[-1]["terminated"].item() and not out[-1]["truncated"].item()
    assert not out[-1]["timeout"].item()
    assert out[-1]["cost"].item() == 10.0
    assert (out[:-1]["cost"] == 0).all()  # only the collision step costs
    assert out[-1]["episode_cost"].item() == 10.0
    assert len(out) < 100  # the leader is 30 m ahead at 4 m/s


@pytest.mark.parametrize("name", ["SmartsIntersection-v0", "SmartsTJunction-v0"])
def test_route_follower_reaches_goal(name):
    # No crossing traffic: the scripted driver follows the route but yields to nobody.
    env = make_env(name, seed=0, traffic_rate=0.0)
    try:
        out = _drive(env, route_following_action)
    finally:
        env.close()
    assert out[-1]["reached_goal"].item()
    assert out[-1]["terminated"].item() and not out[-1]["timeout"].item()
    assert (out["cost"] == 0).all()
    assert out[-1]["reward"].item() > 30.0  # progress + the goal bonus
    assert out[-1]["episode_reward"].item() > 100.0  # about 130 m of route + 30
    assert len(out) < 250


def test_stationary_agent_times_out_without_cost():
    env = make_env("SmartsTJunction-v0", seed=0)  # default traffic on the main road
    try:
        out = _drive(env, lambda obs: np.array([-1.0, 0.0]))  # speed 0
    finally:
        env.close()
    assert len(out) == 250
    assert out[-1]["step_count"].item() == 250
    assert out[-1]["timeout"].item() and out[-1]["truncated"].item()
    assert not out[-1]["terminated"].item()
    assert not out["timeout"][:-1].any()
    assert (out["cost"] == 0).all()
    for flag in ("collision", "off_road", "off_route", "wrong_way", "reached_goal"):
        assert not out[flag].any(), flag


def test_no_sumo_process_left_after_close(tmp_path):
    before = {p.pid for p in _sumo_children()}
    env = make_env("SmartsTJunction-v0", seed=0, num_envs=2, log_dir=str(tmp_path))
    env.rollout(3)
    running = [p for p in _sumo_children() if p.pid not in before]
    assert len(running) == 2  # one SUMO per env, on its own port
    assert any(f.name.startswith("sumo-") for f in tmp_path.iterdir())  # logs went there
    env.close()
    deadline = time.time() + 10.0
    while time.time() < deadline and any(p.pid not in before for p in _sumo_children()):
        time.sleep(0.2)
    # Not even a zombie entry: close() collects the exit status of the SUMO it ended.
    assert not [(p.pid, p.status()) for p in _sumo_children() if p.pid not in before]


def test_evaluation_command_counts_outcomes():
    from coxq_torchrl.evaluation.evaluate_driving import evaluate_driving

    # Two worker processes, no traffic: the route follower reaches the goal every time.
    summary = evaluate_driving(
        "SmartsTJunction-v0", episodes=3, workers=2, kwargs={"traffic_rate": 0.0}
    )
    assert summary["episodes"] == 3 and summary["goal"] == 3
    assert summary["collision"] == summary["timeout"] == 0 and summary["cost_mean"] == 0.0
    stationary = evaluate_driving("SmartsTJunction-v0", episodes=1, workers=1, policy="stationary")
    assert stationary["timeout"] == 1 and stationary["length_mean"] == 250


def test_evaluation_loads_the_checkpointed_actor(tmp_path):
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from toy_run import compose_config

    from coxq_torchrl.checkpoints.store import save_checkpoint
    from coxq_torchrl.configs.validation import validate_config
    from coxq_torchrl.evaluation.evaluate_driving import _make_policy
    from coxq_torchrl.policy import actor_entry
    from coxq_torchrl.trainers import builders

    cfg = validate_config(compose_config("env=SmartsTJunction-v0", "preset=driving",
                                         "algo.hidden=[8,8]"))
    env = make_env("SmartsTJunction-v0", traffic_rate=0.0)
    try:
        trained, loss, _ = builders.make_loss(cfg, env, torch.device("cpu"))
        with torch.no_grad():
            for p in loss.actor_network_params.values(True, True):
                p.add_(torch.randn_like(p))  # "training": the actor moves away from its init
        entry = actor_entry(trained, OBS_DIM, env.action_spec_unbatched)
        save_checkpoint(tmp_path, 100, {"config": cfg, "actor": entry})
        loaded = _make_policy("route", str(tmp_path))
        fresh, _, _ = builders.make_loss(cfg, env, torch.device("cpu"))
    finally:
        env.close()
    td = TensorDict({"observation": torch.randn(4, OBS_DIM)}, batch_size=[4])
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        a_trained = trained(td.clone())["action"]
        a_loaded = loaded(td.clone())["action"]
        a_fresh = fresh(td.clone())["action"]
    torch.testing.assert_close(a_loaded, a_trained)
    assert not torch.allclose(a_fresh, a_trained)
