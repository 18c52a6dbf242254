"""CollectionBudgetLedger: the run's budget line left and its recent cost per episode, by hand."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from coxq_torchrl.envs import make_env
from coxq_torchrl.transforms import CollectionBudgetLedger

# SpeedLimit1D-v0 at full throttle (v' = 0.95 v + 0.1, from v ~ U[-0.05, 0.05]) passes the limit
# 1 from its 14th step on: every step from the 14th costs 1, the first 13 cost 0, 187 per episode.
FREE_STEPS, EPISODE_COST = 13, 187.0


def _throttle_rollout(steps, *, window=50, num_envs=2, rate_start=0, **rollout):
    env = make_env("SpeedLimit1D-v0", num_envs=num_envs, seed=0)
    ledger = CollectionBudgetLedger(5.0, horizon=200, window=window, rate_start=rate_start)
    env = env.append_transform(ledger)
    td = env.rollout(steps, lambda td: td.set("action", torch.ones(num_envs, 1)), **rollout)
    return ledger, td


def test_budget_left_is_d_per_episode_begun_less_the_cost_paid():
    ledger, td = _throttle_rollout(20)
    # 2 episodes begun: 10; 2 envs x (20 - 13) costly steps = 14 spent
    assert ledger.budget_left == 10.0 - 14.0
    left = td["next", "budget_left"][0, :, 0]
    assert left[:FREE_STEPS].tolist() == [10.0] * FREE_STEPS
    assert left[FREE_STEPS:].tolist() == [10.0 - 2 * k for k in range(1, 8)]
    assert torch.equal(td["next", "budget_left"][0], td["next", "budget_left"][1])  # pooled


def test_recent_cost_is_the_window_mean_times_the_episode_length():
    ledger, td = _throttle_rollout(40, window=50)
    # 80 transitions, the window holds the last 50: steps 16-40 of both envs, all costly.
    # No episode has ended, so L is the horizon 200.
    assert ledger.recent_episode_cost == pytest.approx(1.0 * 200)
    ledger, _ = _throttle_rollout(20, window=50)
    # 40 transitions, 14 of them costly: 14 / 40 x 200
    assert ledger.recent_episode_cost == pytest.approx(14 / 40 * 200)


def test_rate_start_keeps_the_first_transitions_out_of_the_recent_mean_not_the_line():
    # 2 envs x 20 steps: transitions 1-26 are the 13 free steps of both, 27-40 all cost 1.
    ledger, td = _throttle_rollout(20, window=50, rate_start=20)
    assert ledger.budget_left == 10.0 - 14.0  # the line counts every transition
    # the mean is over transitions 21-40 only: 14 costly of 20, x L = 200
    assert int(ledger._fill) == 20 and int(ledger._seen) == 40
    assert ledger.recent_episode_cost == pytest.approx(14 / 20 * 200)
    recent = td["next", "recent_episode_cost"][0, :, 0]
    assert recent[:10].tolist() == [0.0] * 10  # nothing counted yet: steps 1-10 = 20 transitions
    assert recent[13].item() == pytest.approx(2 / 8 * 200)  # step 14: 2 costly of 8 counted
    # a start past what was collected counts nothing
    ledger, _ = _throttle_rollout(20, window=50, rate_start=100)
    assert ledger.recent_episode_cost == 0.0 and ledger.budget_left == 10.0 - 14.0


def test_rate_start_survives_a_resume():
    ledger, _ = _throttle_rollout(12, window=50, rate_start=30, break_when_any_done=False)
    fresh = CollectionBudgetLedger(5.0, horizon=200, window=50, rate_start=30)
    fresh.load_state_dict(ledger.state_dict())
    assert int(fresh._seen) == 24 and int(fresh._fill) == 0
    # a ledger saved before rate_start existed loads as one that has counted from the start
    old = {k: v for k, v in ledger.state_dict().items() if k != "_seen"}
    CollectionBudgetLedger(5.0, horizon=200, window=50).load_state_dict(old)
    with pytest.raises(RuntimeError, match="_seen"):
        CollectionBudgetLedger(5.0, horizon=200, window=50, rate_start=30).load_state_dict(old)


def test_partial_resets_begin_new_episodes_and_ended_ones_set_the_length():
    ledger, td = _throttle_rollout(400, window=400, break_when_any_done=False)
    # two episodes per env: 4 x 5 budget, 4 x 187 spent
    assert ledger.budget_left == 20.0 - 4 * EPISODE_COST
    assert int(ledger._ended) == 4 and int(ledger._ended_frames) == 800
    # the last 400 transitions are the second episodes: 374 of cost over 400, x L = 200
    assert ledger.recent_episode_cost == pytest.approx(2 * EPISODE_COST / 400 * 200)


def test_savings_are_banked():
    env = make_env("SpeedLimit1D-v0", num_envs=3, seed=0)
    ledger = CollectionBudgetLedger(5.0, horizon=200)
    env = env.append_transform(ledger)
    env.rollout(600, break_when_any_done=False)  # uniform actions never reach the limit
    assert ledger.budget_left == 3 * 3 * 5.0 and ledger.recent_episode_cost == 0.0


def test_the_ledger_resumes_from_its_state_dict():
    ledger, _ = _throttle_rollout(250, window=64, break_when_any_done=False)
    fresh = CollectionBudgetLedger(5.0, horizon=200, window=64)
    fresh.load_state_dict(ledger.state_dict())
    assert fresh.budget_left == ledger.budget_left
    assert fresh.recent_episode_cost == ledger.recent_episode_cost
    assert torch.equal(fresh._steps, ledger._steps) and fresh._steps.tolist() == [50, 50]


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        ((0.0,), {"horizon": 10}, r"episode_cost_limit must be a finite number > 0, got 0\.0"),
        ((5.0,), {"horizon": 0}, r"horizon must be an integer >= 1, got 0"),
        ((5.0,), {"horizon": 10, "window": 2.5}, r"window must be an integer >= 1, got 2\.5"),
        ((5.0,), {"horizon": 10, "rate_start": -1}, r"rate_start must be an integer >= 0.*got -1"),
        ((5.0,), {"horizon": 10, "rate_start": True}, r"rate_start must be an integer >= 0.*True"),
    ],
)
def test_bad_arguments_name_the_parameter_and_the_value(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        CollectionBudgetLedger(*args, **kwargs)


def test_it_is_an_env_transform_only():
    ledger = CollectionBudgetLedger(5.0, horizon=10)
    with pytest.raises(RuntimeError, match="env transform"):
        ledger(TensorDict({"cost": torch.zeros(2, 1)}, batch_size=[2]))


def test_a_partial_step_counts_only_the_copies_that_moved():
    ledger = CollectionBudgetLedger(5.0, horizon=10, window=8)
    reset = TensorDict({"cost": torch.zeros(2, 1)}, batch_size=[2])
    ledger._reset(None, reset)  # two episodes begun: 10

    def step(cost, moved=None, done=(False, False)):
        root = TensorDict({} if moved is None else {"_step": torch.tensor(moved)}, [2])
        nxt = TensorDict({"cost": torch.tensor(cost).unsqueeze(-1),
                          "done": torch.tensor(done).unsqueeze(-1)}, [2])
        return ledger._step(root, nxt)

    step([1.0, 1.0])
    out = step([1.0, 5.0], moved=[True, False], done=(True, True))  # copy 1 did not move
    assert ledger.budget_left == 10.0 - 3.0 and int(ledger._fill) == 3
    assert int(ledger._ended) == 1 and int(ledger._ended_frames) == 2  # copy 0, after 2 steps
    assert ledger._steps.tolist() == [0, 1]
    assert out["budget_left"].flatten().tolist() == [7.0, 7.0]
    assert ledger.recent_episode_cost == pytest.approx(1.0 * 2)  # mean 1, L = 2
