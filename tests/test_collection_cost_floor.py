"""CollectionCostFloor (the realised-cost PI floor on λ) and LagrangeMultiplier's floor."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from toy_run import compose_config, run_and_close, tiny

from coxq_torchrl.configs.validation import ConfigError, validate_config
from coxq_torchrl.limits import RenamedKeywordError
from coxq_torchrl.objectives import CollectionCostFloor, LagrangeMultiplier
from coxq_torchrl.trainers import Trainer


def _batch(cost, done=None, steps=None) -> TensorDict:
    """A collected batch of shape [envs, time] (or [time]) with the keys the floor reads."""
    cost = torch.as_tensor(cost, dtype=torch.float32)
    done = torch.zeros_like(cost, dtype=torch.bool) if done is None else torch.as_tensor(done)
    steps = torch.ones_like(cost, dtype=torch.long) if steps is None else torch.as_tensor(steps)
    return TensorDict(
        {"next": {"cost": cost.unsqueeze(-1), "done": done.unsqueeze(-1),
                  "step_count": steps.unsqueeze(-1)}},
        batch_size=cost.shape,
    )


def test_recent_episode_cost_is_the_window_mean_times_the_horizon_before_any_episode_ends():
    floor = CollectionCostFloor(5.0, horizon=200, window=4)
    floor.update(_batch([0.0, 1.0, 1.0, 0.0, 1.0, 1.0]), control=False)  # window: 1, 0, 1, 1
    assert floor.recent_episode_cost == pytest.approx(0.75 * 200)
    assert floor.error == pytest.approx(0.75 * 200 / 5 - 1)
    assert floor.floor.item() == 0.0 and floor.integral.item() == 0.0  # control=False


def test_mean_length_of_ended_episodes_scales_the_per_step_cost():
    # Two envs, 3 steps each; env 0's episode ends after 2 steps, env 1's after 3.
    cost = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    done = [[False, True, False], [False, False, True]]
    steps = [[1, 2, 1], [1, 2, 3]]
    floor = CollectionCostFloor(1.0, horizon=100, window=10, length_window=10)
    floor.update(_batch(cost, done, steps), control=False)
    assert floor.mean_episode_length == pytest.approx(2.5)  # (2 + 3) / 2, not T
    assert floor.recent_episode_cost == pytest.approx(2 / 6 * 2.5)


def test_window_keeps_the_newest_steps_in_time_order_for_a_multi_env_batch():
    # [envs=2, time=3]: the newest step is time 2, costs 1 and 1; window 2 keeps exactly those.
    floor = CollectionCostFloor(1.0, horizon=1, window=2)
    floor.update(_batch([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]), control=False)
    assert floor.recent_episode_cost == 1.0


def test_pi_steps_by_hand():
    # D = 2, T = 4, W = 4, kp = 1, ki = 0.1 per transition.
    floor = CollectionCostFloor(2.0, horizon=4, kp=1.0, ki=0.1, window=4, release=0)
    # J = 3/4 * 4 = 3: e = 0.5; I = 0.1 * 4 * 0.5 = 0.2; floor = 0.5 + 0.2
    assert floor.update(_batch([1.0, 1.0, 1.0, 0.0])) == pytest.approx(0.7)
    # [1, 1] overwrites the two oldest entries (1, 1): J = 3 again, e = 0.5;
    # I = 0.2 + 0.1 * 2 * 0.5 = 0.3; floor = 0.5 + 0.3
    assert floor.update(_batch([1.0, 1.0])) == pytest.approx(0.5 + 0.3)
    # four zero-cost steps: J = 0, e = -1; I = max(0, 0.3 - 0.4) = 0; floor = max(0, -1 + 0)
    assert floor.update(_batch([0.0] * 4)) == 0.0
    assert floor.integral.item() == 0.0


def test_floor_rises_at_once_and_is_released_with_time_constant_tau():
    # kp = 1, no integral, W = 2, tau = 8 transitions, D = 1, T = 1.
    floor = CollectionCostFloor(1.0, horizon=1, kp=1.0, ki=0.0, window=2, release=8.0)
    assert floor.update(_batch([3.0, 3.0])) == pytest.approx(2.0)  # e = 3 - 1, up at once
    # cost stops: e = -1, so P + I = -1; the floor decays by exp(-2 / 8) per 2 transitions
    assert floor.update(_batch([0.0, 0.0])) == pytest.approx(2.0 * math.exp(-0.25))
    assert floor.update(_batch([0.0] * 4)) == pytest.approx(2.0 * math.exp(-0.75))
    # a larger demand takes over from the decayed floor at once
    assert floor.update(_batch([5.0, 5.0])) == pytest.approx(4.0)


def test_integral_and_floor_are_capped_at_lambda_max():
    floor = CollectionCostFloor(1.0, horizon=10, kp=0.0, ki=1.0, window=1, lambda_max=3.0)
    # e = 1 * 10 / 1 - 1 = 9 per step: one step of 4 transitions would add 36.
    assert floor.update(_batch([1.0, 1.0, 1.0, 1.0])) == 3.0
    assert floor.integral.item() == 3.0


def test_zero_gains_give_no_floor():
    floor = CollectionCostFloor(1.0, horizon=10, kp=0.0, ki=0.0)
    assert floor.update(_batch([5.0] * 8)) == 0.0


def test_multiplier_value_is_the_larger_of_learned_and_floor_and_its_loss_ignores_the_floor():
    lag = LagrangeMultiplier(0.5)
    lag.set_floor_(2.0)
    assert lag.value.item() == 2.0
    assert lag.learned.item() == pytest.approx(0.5)
    loss = lag.loss(torch.tensor([3.0]), 1.0).sum()  # exp(m) (d - Q_c) = 0.5 * (-2)
    loss.backward()
    assert lag.param.grad.item() == pytest.approx(-1.0)  # the learned λ's gradient, unchanged
    lag.set_floor_(0.1)
    assert lag.value.item() == pytest.approx(0.5)
    linear = LagrangeMultiplier(0.0, parametrisation="linear")
    linear.set_floor_(0.25)
    assert linear.value.item() == 0.25


def test_floor_is_not_in_the_multipliers_state_dict():
    # Checkpoints of the paper's algorithms (no floor) load into the multiplier unchanged.
    lag = LagrangeMultiplier(1.0)
    assert set(lag.state_dict()) == {"param", "lambda_max"}


def test_state_dict_round_trip_resumes_the_controller_exactly():
    a = CollectionCostFloor(2.0, horizon=4, kp=1.0, ki=0.1, window=4, release=10.0)
    a.update(_batch([1.0, 0.0, 1.0], [False, False, True], [1, 2, 3]))
    b = CollectionCostFloor(2.0, horizon=4, kp=1.0, ki=0.1, window=4, release=10.0)
    b.load_state_dict(a.state_dict())
    nxt = _batch([1.0, 1.0])
    assert a.update(nxt) == b.update(nxt.clone())
    assert a.mean_episode_length == b.mean_episode_length == 3.0


def test_apply_sets_the_floor_of_a_loss_multiplier():
    floor = CollectionCostFloor(1.0, horizon=2, kp=1.0, ki=0.0, window=2)
    floor.update(_batch([1.0, 1.0]))  # J = 2, e = 1
    lag = floor.apply_(LagrangeMultiplier(0.5))
    assert lag.value.item() == 1.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(episode_cost_limit=0.0), "episode_cost_limit must be a finite number > 0, got 0.0"),
        (dict(horizon=0), "horizon must be an integer >= 1, got 0"),
        (dict(kp=-1.0), "kp must be a finite number >= 0, got -1.0"),
        (dict(ki=math.inf), "ki must be a finite number >= 0, got inf"),
        (dict(window=2.5), "window must be an integer >= 1, got 2.5"),
        (dict(length_window=0), "length_window must be an integer >= 1, got 0"),
        (dict(release=-1), "release must be a finite number >= 0, got -1"),
        (dict(lambda_max=0.0), "lambda_max must be a finite number > 0, got 0.0"),
    ],
)
def test_bad_arguments_name_the_parameter_and_the_value(kwargs, match):
    args = dict(episode_cost_limit=1.0, horizon=10) | kwargs
    limit = args.pop("episode_cost_limit")
    with pytest.raises(ValueError, match=match):
        CollectionCostFloor(limit, **args)


def test_old_cost_limit_name_is_refused():
    with pytest.raises(RenamedKeywordError, match="episode_cost_limit"):
        CollectionCostFloor(cost_limit=1.0, horizon=10)


def test_missing_cost_is_an_error_not_zero():
    floor = CollectionCostFloor(1.0, horizon=10)
    td = _batch([1.0, 0.0])
    del td["next", "cost"]
    with pytest.raises(KeyError, match="cost signal .*not found.*never treats a missing"):
        floor.update(td)
    td = _batch([1.0, 0.0])
    del td["next", "step_count"]
    with pytest.raises(KeyError, match="step count \\(StepCounter\\).*step_count_key="):
        floor.update(td)


def test_non_finite_cost_is_refused():
    floor = CollectionCostFloor(1.0, horizon=10)
    with pytest.raises(ValueError, match="non-finite"):
        floor.update(_batch([1.0, math.nan]))


def test_bad_floor_value_is_refused():
    with pytest.raises(ValueError, match="floor must be a finite number >= 0, got -1.0"):
        LagrangeMultiplier(1.0).set_floor_(-1.0)


# ---------------------------------------------------------------------------- in the trainer


# A speed limit that random actions cross often: the realised cost is far above D from the start.
# The replay's capacity is fixed, so the part run and the full run sample alike.
PAYS = ["env=SpeedLimit1D-v0", "env.kwargs={speed_limit: 0.05}", "replay.size=160",
        "logger.backend=", "eval.every_frames=0", "logger.log_every_frames=20"]


def _rows(history, key):
    return [(r["frames"], r[key]) for r in history if key in r]


def test_zero_gains_train_exactly_as_coxq(tmp_path):
    common = ["logger.backend=", "eval.every_frames=0", "logger.log_every_frames=20"]
    paper = run_and_close(Trainer(tiny("coxq", *common), tmp_path / "coxq")).history
    floored = run_and_close(Trainer(tiny("coxq_pid", *common, "algo.cost_floor.kp=0",
                                         "algo.cost_floor.ki=0"), tmp_path / "pid")).history
    for key in ("loss/actor", "loss/cost_qvalue", "constraint/lambda", "train/cumulative_cost"):
        assert _rows(floored, key) == _rows(paper, key)
    assert {v for _, v in _rows(floored, "constraint/lambda_floor")} == {0.0}


def test_the_floor_lifts_the_applied_multiplier_and_resumes_exactly(tmp_path):
    full = run_and_close(Trainer(tiny("coxq_pid", *PAYS, "frames=160"), tmp_path / "full"))
    floors = _rows(full.history, "constraint/lambda_floor")
    lambdas = dict(_rows(full.history, "constraint/lambda"))
    assert any(v > 0 for _, v in floors), floors
    # λ as logged (the last update's) is never below the floor set before that update
    for frame, floor in floors:
        if frame in lambdas:
            assert lambdas[frame] >= floor * (1 - 1e-6)
    part = run_and_close(Trainer(tiny("coxq_pid", *PAYS, "frames=100",
                                      "checkpoint.every_frames=100"), tmp_path / "part"))
    resumed = run_and_close(Trainer(tiny("coxq_pid", *PAYS, "frames=160",
                                         "checkpoint.every_frames=100",
                                         f"checkpoint.resume={tmp_path / 'part'}"),
                                    tmp_path / "unused"))
    for key in ("constraint/lambda_floor", "constraint/recent_episode_cost",
                "constraint/lambda", "loss/actor"):
        assert _rows(part.history, key) + _rows(resumed.history, key) == _rows(full.history, key)


# ---------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["algo=coxq_pid", "algo.cost_floor.kp=-1"],
         r"algo\.cost_floor\.kp must be a finite number >= 0, got -1"),
        (["algo=coxq_pid", "algo.cost_floor.window=0"],
         r"algo\.cost_floor\.window must be an integer >= 1, got 0"),
        (["algo=coxq_pid", "env.episode_cost_limit=0"],
         r"algo\.cost_floor\.enabled=true needs env\.episode_cost_limit > 0 .* got 0"),
        (["algo=cppo_pid", "algo.cost_floor.enabled=true"],
         r"algo\.cost_floor\.enabled=true: algo\.loss=cppo_pid sets λ from its own PID"),
    ],
)
def test_bad_floor_configs_are_refused_before_building(overrides, match):
    with pytest.raises(ConfigError, match=match):
        validate_config(compose_config("env=ToyHazard-v0", *overrides))


def test_floor_is_off_in_every_paper_algorithm_and_on_in_coxq_pid():
    for algo in ("coxq", "tqc_lag", "orac", "orac_authors", "sac_lag", "cal", "cppo_pid"):
        assert not compose_config(f"algo={algo}").algo.cost_floor.enabled, algo
    pid = compose_config("algo=coxq_pid").algo
    coxq = compose_config("algo=coxq").algo
    assert pid.cost_floor.enabled and pid.name == "coxq_pid"
    # everything else is COX-Q's
    assert {k: v for k, v in pid.items() if k not in ("name", "cost_floor")} == {
        k: v for k, v in coxq.items() if k not in ("name", "cost_floor")}
