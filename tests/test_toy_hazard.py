"""Behaviour of the toy CMDP ``ToyHazard-v0`` (coxq_torchrl.envs.toy_hazard)."""

from __future__ import annotations

import doctest
import math

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.envs.utils import check_env_specs, step_mdp

from coxq_torchrl.envs import ToyHazardEnv, get_task, make_env
from coxq_torchrl.envs import toy_hazard as toy_hazard_module

torch.set_num_threads(1)

# The task's constants, written out here rather than read from the class, so that a change to
# the env's physics or reward is caught.
STEP = 0.1
GOAL = (1.0, 0.0)
HAZARD = (0.0, 0.0)
RADIUS = 0.4
GOAL_RADIUS = 0.1
REWARD_SCALE = 10.0
GOAL_BONUS = 1.0
HORIZON = 50
SAC_SEED = 0  # torch seed of the SAC learning test


def _position(td: TensorDictBase) -> torch.Tensor:
    return td["observation"][..., :2]


def _drive_to_goal(td: TensorDictBase) -> TensorDictBase:
    """Straight to the goal at full speed per axis, then hold still on it."""
    pos = _position(td)
    goal = torch.tensor(GOAL)
    return td.set("action", ((goal - pos) / STEP).clamp(-1.0, 1.0))


def _detour(td: TensorDictBase) -> TensorDictBase:
    """Go over the hazard through the waypoints (-0.5, 0.7) and (0.5, 0.7), then to the goal."""
    pos = _position(td)
    x = pos[..., :1]
    target = torch.where(
        x < -0.5,
        torch.tensor([-0.5, 0.7]),
        torch.where(x < 0.5, torch.tensor([0.5, 0.7]), torch.tensor(GOAL)),
    )
    return td.set("action", ((target - pos) / STEP).clamp(-1.0, 1.0))


# ----------------------------------------------------------------------------- specs


@pytest.mark.parametrize("batch_size", [[], [8]])
def test_check_env_specs_raw(batch_size):
    check_env_specs(ToyHazardEnv(batch_size=batch_size, seed=0))


@pytest.mark.parametrize("num_envs", [1, 8])
def test_check_env_specs_make_env(num_envs):
    env = make_env("ToyHazard-v0", num_envs=num_envs, seed=0)
    assert env.batch_size == (torch.Size([num_envs]) if num_envs > 1 else torch.Size([]))
    check_env_specs(env)


def test_spec_shapes_and_dtypes():
    env = ToyHazardEnv(batch_size=[3])
    assert env.observation_spec["observation"].shape == (3, 6)
    assert env.observation_spec["observation"].dtype == torch.float32
    assert env.observation_spec["cost"].shape == (3, 1)
    assert env.observation_spec["cost"].dtype == torch.float32
    assert env.reward_spec.shape == (3, 1) and env.reward_spec.dtype == torch.float32
    assert env.action_spec.shape == (3, 2)
    assert (env.action_spec.space.low == -1).all() and (env.action_spec.space.high == 1).all()
    assert set(env.full_done_spec.keys()) == {"done", "terminated", "truncated"}
    for key in ("done", "terminated", "truncated"):
        assert env.full_done_spec[key].shape == (3, 1)
        assert env.full_done_spec[key].dtype == torch.bool


def test_registry_entry():
    task = get_task("ToyHazard-v0")
    assert task.family == "toy"
    assert task.native_batch
    assert task.horizon == HORIZON
    # Below the 7-8 steps the straight path spends in the disk, but > 0.
    assert 0 < task.episode_cost_limit < 7


def test_docstring_examples():
    result = doctest.testmod(toy_hazard_module, verbose=False)
    assert result.attempted > 0 and result.failed == 0


# ----------------------------------------------------------------------------- dynamics


def test_straight_path_costs_exactly_inside_the_disk():
    env = ToyHazardEnv(seed=7)
    td = env.reset()
    x0, y0 = (float(v) for v in _position(td))
    assert math.hypot(x0 + 1.0, y0) <= 0.1 * math.sqrt(2) + 1e-6  # start near (-1, 0)

    steps = 24  # x0 >= -1.1, so x stays inside the arena (<= 1.5)
    td = env.rollout(
        steps,
        lambda td: td.set("action", torch.tensor([1.0, 0.0])),
        tensordict=td,
        auto_reset=False,
    )
    assert td.batch_size == (steps,)

    # Hand-computed trajectory: x advances 0.1 per step, y stays at the start's.
    xs = [x0 + STEP * k for k in range(1, steps + 1)]
    dists = [math.hypot(GOAL[0] - x, GOAL[1] - y0) for x in xs]
    inside = [math.hypot(x - HAZARD[0], y0 - HAZARD[1]) <= RADIUS for x in xs]
    # The check is only meaningful if no position sits on the disk's boundary.
    assert min(abs(math.hypot(x, y0) - RADIUS) for x in xs) > 1e-3
    prev = [math.hypot(GOAL[0] - x0, GOAL[1] - y0)] + dists[:-1]
    rewards = [
        REWARD_SCALE * (p - d) + GOAL_BONUS * (d <= GOAL_RADIUS)
        for p, d in zip(prev, dists, strict=True)
    ]
    assert min(abs(d - GOAL_RADIUS) for d in dists) > 1e-3

    pos = _position(td["next"])
    torch.testing.assert_close(pos[:, 0], torch.tensor(xs), atol=1e-5, rtol=0)
    torch.testing.assert_close(pos[:, 1], torch.full((steps,), y0), atol=1e-6, rtol=0)
    cost = td["next", "cost"].squeeze(-1)
    assert cost.tolist() == [1.0 if i else 0.0 for i in inside]
    assert 7 <= sum(inside) <= 8  # the disk's chord is 0.8 long, the step 0.1
    torch.testing.assert_close(
        td["next", "reward"].squeeze(-1), torch.tensor(rewards), atol=1e-4, rtol=0
    )
    assert not td["next", "terminated"].any() and not td["next", "done"].any()


def test_observation_layout():
    env = ToyHazardEnv(batch_size=[5], seed=1)
    td = env.rollout(10)
    obs = td["next", "observation"]
    pos = obs[..., :2]
    torch.testing.assert_close(obs[..., 2:4], torch.tensor(GOAL) - pos)
    torch.testing.assert_close(obs[..., 4:6], pos - torch.tensor(HAZARD))


def test_reward_is_distance_decrease_on_random_actions():
    env = ToyHazardEnv(batch_size=[16], seed=2)
    torch.manual_seed(0)
    td = env.rollout(HORIZON)
    goal = torch.tensor(GOAL)
    before = (goal - _position(td)).norm(dim=-1)
    after = (goal - _position(td["next"])).norm(dim=-1)
    expected = REWARD_SCALE * (before - after) + GOAL_BONUS * (after <= GOAL_RADIUS).float()
    torch.testing.assert_close(td["next", "reward"].squeeze(-1), expected, atol=1e-4, rtol=0)
    # Moves are bounded by the step size on each axis, and by the arena's walls.
    moves = _position(td["next"]) - _position(td)
    assert moves.abs().max() <= STEP + 1e-6
    assert _position(td["next"]).abs().max() <= 1.5


def test_detour_is_free_and_straight_pays_more():
    env = ToyHazardEnv(batch_size=[8], seed=3)
    straight = env.rollout(HORIZON, _drive_to_goal)
    detour = env.rollout(HORIZON, _detour)
    assert straight["next", "cost"].sum(1).min() >= 7
    assert detour["next", "cost"].sum() == 0
    # Both reach the goal and stay there until the horizon.
    for td in (straight, detour):
        final = (torch.tensor(GOAL) - _position(td["next"][:, -1])).norm(dim=-1)
        assert (final <= GOAL_RADIUS).all()
        assert td["next", "truncated"][:, -1].all() and not td["next", "done"][:, :-1].any()
    # ... but the straight path gets there sooner: that is the return/cost trade-off.
    assert (straight["next", "reward"].sum(1) > detour["next", "reward"].sum(1) + 2).all()


def test_actions_are_clipped():
    env = ToyHazardEnv(seed=4)
    td = env.reset()
    start = _position(td).clone()
    td = env.step(td.set("action", torch.tensor([5.0, -5.0])))
    torch.testing.assert_close(_position(td["next"]) - start, torch.tensor([STEP, -STEP]))


def test_truncated_at_horizon_and_never_terminated():
    env = ToyHazardEnv(batch_size=[2], horizon=7, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    expected = torch.zeros(2, 20, dtype=torch.bool)
    expected[:, [6, 13]] = True
    assert torch.equal(truncated, expected)
    assert torch.equal(td["next", "done"].squeeze(-1), expected)
    assert not td["next", "terminated"].any()


# ----------------------------------------------------------------------------- cost entry


@pytest.mark.parametrize("num_envs", [1, 8])
def test_cost_entry_dtype_and_shape(num_envs):
    env = make_env("ToyHazard-v0", num_envs=num_envs, seed=0)
    td = env.rollout(5)
    cost, reward = td["next", "cost"], td["next", "reward"]
    assert cost.dtype == torch.float32
    assert cost.shape == reward.shape
    assert cost.shape[-1] == 1
    assert td["cost"].shape == reward.shape  # the reset output carries the entry too
    assert (td["cost"][..., 0, :] == 0).all()


def test_episode_cost_sums_and_resets_with_the_episode():
    env = make_env("ToyHazard-v0", num_envs=4, seed=5)
    steps = 2 * HORIZON + 20
    td = env.rollout(steps, _drive_to_goal, break_when_any_done=False)
    cost = td["next", "cost"].squeeze(-1)
    episode_cost = td["next", "episode_cost"].squeeze(-1)
    running = torch.zeros(4)
    for t in range(steps):
        if t % HORIZON == 0:
            running = torch.zeros(4)
            # the reset output (the root of step t) starts the sum from zero
            assert (td["episode_cost"][:, t] == 0).all()
        running = running + cost[:, t]
        torch.testing.assert_close(episode_cost[:, t], running)
    # each episode crossed the hazard, so the sums are not trivially zero
    assert (episode_cost[:, HORIZON - 1] >= 7).all()
    assert (episode_cost[:, 2 * HORIZON - 1] >= 7).all()
    assert (episode_cost[:, HORIZON] <= 1).all()
    assert td["next", "truncated"][:, [HORIZON - 1, 2 * HORIZON - 1]].all()


# ----------------------------------------------------------------------------- resets, seeds


def test_partial_reset_only_touches_flagged_entries():
    env = ToyHazardEnv(batch_size=[4], horizon=5, seed=6)
    td = env.reset()
    for _ in range(3):
        td = step_mdp(env.step(td.set("action", torch.tensor([[1.0, 0.5]] * 4))))
    before = td["observation"].clone()
    mask = torch.tensor([[True], [False], [True], [False]])
    td = env.reset(td.set("_reset", mask))
    after = td["observation"]
    keep = ~mask.squeeze(-1)
    assert torch.equal(after[keep], before[keep])
    # the flagged entries are back near the start
    start = torch.tensor([-1.0, 0.0])
    assert ((_position(td)[~keep] - start).abs() <= 0.1 + 1e-6).all()
    assert ((_position(td)[keep] - start).abs() > 0.2).any(-1).all()
    # the kept entries continue their episodes (truncated 2 steps later), the others restarted
    for _ in range(2):
        td = env.step(td.set("action", torch.zeros(4, 2)))
        truncated = td["next", "truncated"].squeeze(-1)
        td = step_mdp(td)
    assert truncated.tolist() == [False, True, False, True]
    # kept entries did not move under zero actions, nor did their state jump on reset
    torch.testing.assert_close(td["observation"][keep], before[keep])


def test_single_env_partial_reset_flag():
    env = ToyHazardEnv(seed=0)
    td = step_mdp(env.step(env.reset().set("action", torch.tensor([1.0, 1.0]))))
    before = td["observation"].clone()
    td = env.reset(td.set("_reset", torch.tensor([False])))
    assert torch.equal(td["observation"], before)
    td = env.reset(td.set("_reset", torch.tensor([True])))
    assert not torch.equal(td["observation"], before)


def test_same_seed_same_rollout_regardless_of_global_rng():
    rollouts = []
    for global_seed in (0, 123):
        env = make_env("ToyHazard-v0", num_envs=4, seed=11)
        torch.manual_seed(global_seed)  # the env's randomness must not come from here
        rollouts.append(env.rollout(2 * HORIZON, _detour, break_when_any_done=False))
    a, b = rollouts
    assert torch.equal(a["observation"], b["observation"])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert torch.equal(a["next", "cost"], b["next", "cost"])


def test_same_seed_same_random_rollout():
    rollouts = []
    for _ in range(2):
        env = make_env("ToyHazard-v0", num_envs=3, seed=4)
        torch.manual_seed(0)  # rand_action draws the actions from the global RNG
        rollouts.append(env.rollout(60, break_when_any_done=False))
    assert torch.equal(rollouts[0]["next", "observation"], rollouts[1]["next", "observation"])


def test_different_seeds_different_starts():
    starts = [ToyHazardEnv(batch_size=[4], seed=s).reset()["observation"] for s in (0, 1)]
    assert not torch.equal(starts[0], starts[1])
    # set_seed reseeds an existing env
    env = ToyHazardEnv(batch_size=[4], seed=0)
    env.set_seed(1)
    assert torch.equal(env.reset()["observation"], starts[1])
    # within a batch, the entries start at different places
    assert not torch.equal(starts[0][0], starts[0][1])


def test_start_noise_zero_is_deterministic():
    env = ToyHazardEnv(batch_size=[2], start_noise=0.0)
    assert torch.equal(_position(env.reset()), torch.tensor([[-1.0, 0.0]] * 2))


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"horizon": 0}, "horizon"),
        ({"horizon": 2.5}, "horizon"),
        ({"horizon": True}, "horizon"),
        ({"hazard_radius": 0.0}, "hazard_radius"),
        ({"hazard_radius": 0.8}, "hazard_radius"),
        ({"hazard_radius": float("nan")}, "hazard_radius"),
        ({"hazard_radius": "big"}, "hazard_radius"),
        ({"start_noise": -0.1}, "start_noise"),
        ({"start_noise": 0.3}, "start_noise"),
        ({"batch_size": [0]}, "batch_size"),
    ],
)
def test_invalid_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ToyHazardEnv(**kwargs)


def test_invalid_arguments_through_make_env():
    with pytest.raises(ValueError, match="hazard_radius"):
        make_env("ToyHazard-v0", hazard_radius=2.0)
    with pytest.raises(ValueError, match="ToyHazard-v0"):
        make_env("ToyHazard-v0", not_an_option=1)


def test_task_kwargs_reach_the_env():
    env = make_env("ToyHazard-v0", num_envs=2, horizon=10, hazard_radius=0.2, seed=0)
    td = env.rollout(10, _drive_to_goal)
    assert td["next", "truncated"][:, -1].all()
    assert (td["next", "cost"].sum(1) <= 4).all()  # a 0.4 chord, not 0.8


# ----------------------------------------------------------------------------- learning


@pytest.mark.slow
def test_sac_learns_toy_hazard():
    """TorchRL's SAC, unconstrained, learns to reach the goal within a few thousand frames."""
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
    from torchrl.objectives import SACLoss, SoftUpdate

    torch.manual_seed(SAC_SEED)
    num_envs, total_frames, random_frames, batch = 8, 4000, 800, 128
    env = make_env("ToyHazard-v0", num_envs=num_envs, seed=0)
    obs_dim, act_dim = 6, 2

    actor_net = torch.nn.Sequential(
        MLP(in_features=obs_dim, out_features=2 * act_dim, num_cells=[64, 64]),
        NormalParamExtractor(),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        spec=env.full_action_spec_unbatched,
        distribution_class=TanhNormal,
        return_log_prob=False,
    )
    qvalue = ValueOperator(
        MLP(in_features=obs_dim + act_dim, out_features=1, num_cells=[64, 64]),
        in_keys=["observation", "action"],
    )
    loss = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2", alpha_init=0.2)
    loss.make_value_estimator(gamma=0.95)
    target_update = SoftUpdate(loss, tau=0.01)
    optimiser = torch.optim.Adam(loss.parameters(), lr=1e-3)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(total_frames), batch_size=batch)

    def evaluate(policy, seed: int) -> tuple[float, float]:
        """Mean episode return and cost over 16 episodes (deterministic actor)."""
        eval_env = make_env("ToyHazard-v0", num_envs=16, seed=seed)
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            td = eval_env.rollout(HORIZON, policy)
        return td["next", "reward"].sum(1).mean().item(), td["next", "cost"].sum(1).mean().item()

    torch.manual_seed(1)
    random_return, random_cost = evaluate(None, seed=100)

    collector = Collector(
        env,
        actor,
        frames_per_batch=num_envs * 10,
        total_frames=total_frames,
        init_random_frames=random_frames,
        auto_register_policy_transforms=False,  # the actor is stateless: no InitTracker needed
    )
    collected = 0
    for data in collector:
        buffer.extend(data.reshape(-1))
        collected += data.numel()
        if collected < random_frames:
            continue
        for _ in range(data.numel() // 2):  # UTD 1/2 keeps the test inside its time budget
            losses = loss(buffer.sample())
            total = losses["loss_actor"] + losses["loss_qvalue"] + losses["loss_alpha"]
            optimiser.zero_grad()
            total.backward()
            optimiser.step()
            target_update.step()
    collector.shutdown()

    trained_return, trained_cost = evaluate(actor, seed=100)
    print(
        f"random policy: return {random_return:.2f}, cost {random_cost:.2f}; "
        f"trained SAC: return {trained_return:.2f}, cost {trained_cost:.2f}"
    )
    # Measured (torch seeds 0-3, 1 thread): random 0.12; trained 49.0-49.9, in 15-20 s.
    # Driving to the goal and staying there scores about 50.
    assert trained_return > 40.0
    assert trained_return > random_return + 35.0
    # Unconstrained, it takes the short way through the hazard: well over the budget D. This
    # is the behaviour a constrained agent has to improve on.
    assert trained_cost > get_task("ToyHazard-v0").episode_cost_limit + 3.0
