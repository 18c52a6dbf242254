"""coxq_torchrl.collectors: make_collector (one δ across collector workers, atomic weight sync)
and make_replay_buffer (stores only what the loss reads)."""

import math
import warnings

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from coxq_torchrl.collectors import SyncedDelta, make_collector, make_replay_buffer
from coxq_torchrl.envs import make_env
from coxq_torchrl.modules import make_tanh_normal_actor
from coxq_torchrl.transforms import CostRecentBudget
from coxq_torchrl.transforms.observation_norm import add_observation_norm

LOSS_KEYS = [("next", "cost"), ("next", "done"), ("next", "observation"), ("next", "reward"),
             ("next", "terminated"), "action", "observation"]


def toy_fn():
    return make_env("ToyHazard-v0", num_envs=2, seed=0)


class _BudgetedToy:
    """A worker env that (wrongly) carries its own budget."""

    def __call__(self):
        env = make_env("ToyHazard-v0", num_envs=2, seed=0)
        return env.append_transform(CostRecentBudget(q_cost_limit=1.0, gamma=0.99, window=8))


def _actor():
    return make_tanh_normal_actor(6, make_env("ToyHazard-v0").action_spec_unbatched,
                                  num_cells=[8])


def _budget(**kw):
    # Every ToyHazard start is far from the hazard: costs 0 < d, so δ grows at every step.
    return CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=64, lr=1e-2, frozen=False, **kw)


# ---------------------------------------------------------------------------- workers: one δ
def test_workers_act_with_the_main_process_delta_sent_with_the_weights():
    budget = _budget()
    collector = make_collector(toy_fn, _actor(), frames_per_batch=8, total_frames=24,
                               workers=2, budget=budget)
    seen, expected = [], [budget.delta]
    try:
        for batch in collector:
            seen.append(batch["cox_delta"])
            expected.append(budget.delta)
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
    assert len(seen) == 3
    # Each batch was collected with δ as the main process's budget left it after the previous
    # batch (the first with the initial δ), in every worker and env.
    for used, delta in zip(seen, expected, strict=False):
        torch.testing.assert_close(used, torch.full_like(used, delta))
    # One adaptation over all workers: every transition counted once, one Adam step each.
    assert budget.collected == 24 and budget._adam_t.item() == 24
    assert expected[0] == pytest.approx(math.e) and expected[1] > expected[0]
    assert expected[3] > expected[2] > expected[1]


def test_worker_delta_follows_a_single_process_budget_step_for_step():
    """Fed one time step at a time, the main budget takes the steps a budget attached to a
    batched env of all the workers' envs would take on the same costs."""
    budget, reference = _budget(), _budget()
    collector = make_collector(toy_fn, _actor(), frames_per_batch=8, total_frames=16,
                               workers=2, budget=budget)
    try:
        for batch in collector:
            cost = batch["next", "cost"]  # [workers, envs, time, 1]
            for t in range(cost.shape[-2]):
                reference.observe(cost[..., t, :])
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
    assert budget.delta == reference.delta and budget.recent_cost == reference.recent_cost


def test_worker_envs_with_their_own_budget_are_refused():
    collector = make_collector(_BudgetedToy(), _actor(), frames_per_batch=8, total_frames=16,
                               workers=2, budget=_budget())
    try:
        with pytest.raises(ValueError, match="workers' envs carry their own CostRecentBudget"):
            next(iter(collector))
    finally:
        collector.shutdown()


def test_single_process_budget_is_the_env_transform():
    budget = _budget()
    env = toy_fn().append_transform(budget)
    collector = make_collector(env, _actor(), frames_per_batch=4, total_frames=8, budget=budget)
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    assert any(t is budget for t in env.transform)
    # Per step, as an env transform: δ after each step is written with the step.
    deltas = torch.cat([b["next", "cox_delta"][0, :, 0] for b in batches])
    assert deltas.shape == (4,) and (deltas.diff() > 0).all()
    assert budget.collected == 8


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(frames_per_batch=0), r"frames_per_batch must be an integer >= 1, got 0"),
        (dict(total_frames=-3), r"total_frames must be an integer >= 1, got -3"),
        (dict(init_random_frames=-1), r"init_random_frames must be an integer >= 0, got -1"),
        (dict(workers=2, frames_per_batch=3), r"frames_per_batch=3 must be a multiple of "
                                              r"workers=2"),
        (dict(workers=2, env="instance"), r"workers=2 needs env constructors"),
        (dict(workers=2, env=[toy_fn] * 3), r"env must be one callable or 2 callables"),
        (dict(budget=1.0), r"budget must be a CostRecentBudget or None, got 1.0"),
    ],
)
def test_make_collector_rejects_bad_arguments(kwargs, message):
    args = dict(frames_per_batch=4, total_frames=8)
    env = kwargs.pop("env", toy_fn)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        make_collector(toy_fn() if env == "instance" else env, _actor(), **args)


def test_budget_of_another_env_is_refused():
    budget = _budget()
    other = toy_fn().append_transform(budget)  # noqa: F841 (keeps the other env alive)
    with pytest.raises(ValueError, match="transform of another env"):
        make_collector(toy_fn(), _actor(), frames_per_batch=4, total_frames=8, budget=budget)


def test_a_budget_the_env_lacks_is_refused_and_the_env_left_alone():
    budget, env = _budget(), toy_fn()
    before = list(env.transform)
    with pytest.raises(ValueError, match=r"budget is not a transform of env: .* Append it "
                                         r"first: env = env.append_transform\(budget\)"):
        make_collector(env, _actor(), frames_per_batch=4, total_frames=8, budget=budget)
    assert list(env.transform) == before and budget.parent is None
    # The same from an env constructor: make_collector does not append to what it builds.
    with pytest.raises(ValueError, match="budget is not a transform of env"):
        make_collector(toy_fn, _actor(), frames_per_batch=4, total_frames=8, budget=budget)


# ------------------------------------------------------------------ when δ starts adapting
def _frozen_budget(**kw):
    return CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=64, lr=1e-2, **kw)


def test_a_budget_without_a_schedule_starts_when_the_random_frames_end():
    # Created frozen with no unfreeze_after (the constructor's default): make_collector holds
    # δ through its 4 random transitions, then adapts every transition after them.
    budget = _frozen_budget()
    env = toy_fn().append_transform(budget)
    collector = make_collector(env, _actor(), frames_per_batch=4, total_frames=12,
                               init_random_frames=4, budget=budget)
    assert budget.frozen and budget.unfreeze_after == 4
    try:
        batches = list(collector)
    finally:
        collector.shutdown()
    first = batches[0]["next", "cox_delta"]
    assert (first == torch.tensor(math.e, dtype=torch.float32)).all()
    assert not budget.frozen and budget.collected == 12 and budget._adam_t.item() == 8
    assert budget.delta > math.e


def test_a_budget_with_its_own_schedule_or_frozen_on_purpose_keeps_it():
    scheduled = _frozen_budget(unfreeze_after=6)
    env = toy_fn().append_transform(scheduled)
    make_collector(env, _actor(), frames_per_batch=4, total_frames=8, init_random_frames=2,
                   budget=scheduled).shutdown()
    assert scheduled.unfreeze_after == 6
    held = _frozen_budget().freeze()
    env = toy_fn().append_transform(held)
    collector = make_collector(env, _actor(), frames_per_batch=4, total_frames=8,
                               init_random_frames=2, budget=held)
    try:
        list(collector)
    finally:
        collector.shutdown()
    assert held.frozen and held.unfreeze_after is None and held.delta == math.e


def test_workers_budget_without_a_schedule_starts_when_the_random_frames_end():
    budget = _frozen_budget()
    collector = make_collector(toy_fn, _actor(), frames_per_batch=8, total_frames=16,
                               init_random_frames=8, workers=2, budget=budget)
    try:
        for _ in collector:
            collector.update_policy_weights_()
    finally:
        collector.shutdown()
    assert budget.collected == 16 and budget._adam_t.item() == 8


# ------------------------------------------------------------------------- torchrl 0.15/0.16
def _cox_policy(env):
    from conftest import coxq_loss_of

    from coxq_torchrl.modules import COXExplorationModule

    loss = coxq_loss_of(seed=None, obs_dim=env.observation_spec["observation"].shape[-1],
                        spec=env.action_spec_unbatched, hidden=[8], q_cost_limit=1.0,
                        lambda_init=1.0)
    return COXExplorationModule(loss.actor_network, loss, mode="cox")


def test_plain_collector_with_the_exploration_policy_raises_no_future_warning():
    # TorchRL 0.15 warns (FutureWarning) for any module policy on an env without "is_init",
    # and 0.16 appends an InitTracker; make_env's envs carry one, so there is nothing to do.
    from torchrl.collectors import Collector

    env = toy_fn()
    policy = _cox_policy(env)
    with warnings.catch_warnings():
        warnings.simplefilter("error", FutureWarning)
        plain = Collector(env, policy, frames_per_batch=4, total_frames=4)
        try:
            plain_keys = set(next(iter(plain)).keys(True, True))
        finally:
            plain.shutdown()
        # What torchrl 0.16's default does: nothing is missing, so nothing is appended.
        env16 = toy_fn()
        n = len(env16.transform)
        Collector(env16, policy, frames_per_batch=4, total_frames=4,
                  auto_register_policy_transforms=True).shutdown()
        assert len(env16.transform) == n
        ours = make_collector(toy_fn(), policy, frames_per_batch=4, total_frames=4)
        try:
            our_keys = set(next(iter(ours)).keys(True, True))
        finally:
            ours.shutdown()
    assert ("next", "is_init") in plain_keys and "is_init" in plain_keys
    assert our_keys == plain_keys


def test_synced_delta_is_a_buffer_of_the_policy_weights():
    synced = SyncedDelta(_actor(), delta=0.5)
    assert "delta" in dict(synced.named_buffers())
    out = synced(TensorDict(observation=torch.zeros(3, 6), batch_size=[3]))
    assert out["cox_delta"].shape == (3, 1) and (out["cox_delta"] == 0.5).all()
    with pytest.raises(ValueError, match="delta must be a number >= 0, got -1"):
        SyncedDelta(_actor(), delta=-1)


# ------------------------------------------------------------------------------------ replay
def test_replay_stores_only_the_loss_keys_flattened():
    env = toy_fn()
    policy = TensorDictModule(lambda o: torch.zeros(*o.shape[:-1], 2), ["observation"],
                              ["action"])
    batch = env.rollout(5, policy)
    batch.set(("cox", "eta"), torch.ones(2, 5, 1))
    replay = make_replay_buffer(100, 4, keys=LOSS_KEYS)
    replay.extend(batch)
    assert len(replay) == 10
    stored = set(replay.storage[:].keys(True, True)) - {"index"}
    assert stored == set(LOSS_KEYS)
    torch.testing.assert_close(replay.storage[:]["next", "cost"], batch["next", "cost"].reshape(
        -1, 1))


def test_replay_renormalises_observations_with_the_live_statistics():
    env = toy_fn()
    norm = add_observation_norm(env)
    batch = env.rollout(6)
    replay = make_replay_buffer(100, 12, keys=LOSS_KEYS, env=env)
    replay.extend(batch)
    stored = set(replay.storage[:].keys(True, True))
    assert "observation_raw" in stored and "observation" not in stored
    env.rollout(6)  # the statistics move after storing
    sample = replay.sample()
    loc, scale = norm.loc["observation"], norm.scale["observation"]
    torch.testing.assert_close(sample["observation"], (sample["observation_raw"] - loc) / scale)


def test_replay_missing_loss_key_is_an_error():
    replay = make_replay_buffer(10, 2, keys=LOSS_KEYS)
    batch = toy_fn().rollout(2).exclude(("next", "cost"))
    with pytest.raises(KeyError, match=r"the batch to store lacks \[\(.*next.*cost.*\)\]"):
        replay.extend(batch)


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        ((0, 1), {}, r"size must be an integer >= 1, got 0"),
        ((10, 0), {}, r"batch_size must be an integer >= 1, got 0"),
        ((10, 11), {}, r"batch_size=11 exceeds the buffer size=10"),
        ((10, 2), {"keys": []}, r"keys must name at least one entry"),
    ],
)
def test_make_replay_buffer_rejects_bad_arguments(args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_replay_buffer(*args, **{"keys": LOSS_KEYS, **kwargs})
