"""CostRecentBudget: the δ macro-adaptation (docs/ALGORITHM.md, "Macro-adaptation of δ")."""

import math
import sys
import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import Composite, Unbounded
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs

from coxq_torchrl.envs import make_env
from coxq_torchrl.transforms import CostRecentBudget

LR = 1e-4
LOG_CAP = math.log(6.0)
B1, B2, EPS = 0.9, 0.999, 1e-8


class ScriptedCostEnv(EnvBase):
    """Emits a scripted cost per step: step k (from 0) gives ``costs[k]`` (shape ``batch``)."""

    def __init__(self, costs, batch_size=(), with_cost=True):
        super().__init__(batch_size=torch.Size(batch_size))
        self.costs = [torch.as_tensor(c, dtype=torch.float32) for c in costs]
        self.with_cost = with_cost
        self.k = 0
        shape = (*self.batch_size, 1)
        obs = Composite(observation=Unbounded(shape=shape), shape=self.batch_size)
        if with_cost:
            obs["cost"] = Unbounded(shape=shape)
        self.observation_spec = obs
        self.action_spec = Unbounded(shape=shape)
        self.reward_spec = Unbounded(shape=shape)

    def _zeros(self):
        return torch.zeros((*self.batch_size, 1))

    def _reset(self, tensordict):
        out = TensorDict({"observation": self._zeros()}, self.batch_size)
        if self.with_cost:
            out["cost"] = self._zeros()
        return out

    def _step(self, tensordict):
        out = TensorDict(
            {
                "observation": self._zeros(),
                "reward": self._zeros(),
                "done": torch.zeros((*self.batch_size, 1), dtype=torch.bool),
            },
            self.batch_size,
        )
        if self.with_cost:
            out["cost"] = self.costs[self.k % len(self.costs)].reshape(*self.batch_size, 1)
        self.k += 1
        return out

    def _set_seed(self, seed):
        pass


def scripted(costs, batch_size=(), **budget_kwargs):
    kwargs = {"q_cost_limit": 2.5, "gamma": 0.99, "window": 2560, "lr": LR, "frozen": False}
    kwargs.update(budget_kwargs)
    budget = CostRecentBudget(**kwargs)
    env = TransformedEnv(ScriptedCostEnv(costs, batch_size), budget)
    return env, budget


def reference_adam(log_delta, cbars, d, lr=LR, cap=LOG_CAP):
    """torch.optim.Adam on a float64 log δ with loss δ (c̄ − d), one step per c̄, then the cap."""
    param = torch.tensor(log_delta, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([param], lr=lr, betas=(B1, B2), eps=EPS)
    out = []
    for cbar in cbars:
        opt.zero_grad()
        (param.exp() * (cbar - d)).backward()
        opt.step()
        with torch.no_grad():
            param.clamp_(max=cap)
        out.append(param.item())
    return out


# ------------------------------------------------------------------------------- the update rule
def test_first_adam_steps_under_zero_cost_match_hand_computation():
    d = 2.5
    env, budget = scripted([[0.0]], q_cost_limit=d)
    env.reset()
    td = env.rand_action()
    # Hand-unrolled Adam with c̄ = 0, g_t = δ_{t-1} (0 − d), θ = log δ.
    theta, m, v, got = 1.0, 0.0, 0.0, []
    expected = []
    for t in (1, 2, 3):
        g = math.exp(theta) * (0.0 - d)
        m = B1 * m + (1 - B1) * g
        v = B2 * v + (1 - B2) * g * g
        theta = theta - LR * (m / (1 - B1**t)) / (math.sqrt(v / (1 - B2**t)) + EPS)
        expected.append(theta)
        td = env.step(td)
        got.append(math.log(budget.delta))
        assert td["next", "cox_delta"].item() == pytest.approx(budget.delta, rel=1e-6)
    assert got == pytest.approx(expected, abs=1e-12)
    # Adam's early steps are ≈ lr each: δ rises at the configured rate.
    assert got == pytest.approx([1 + LR, 1 + 2 * LR, 1 + 3 * LR], abs=1e-9)


def test_delta_falls_under_high_cost_and_matches_torch_adam():
    d = 2.5
    env, budget = scripted([[1.0]], q_cost_limit=d)  # c̄ = 1 / (1 − 0.99) = 100 > d
    td = env.rand_action(env.reset())
    deltas = []
    for _ in range(20):
        td = env.step(td)
        deltas.append(math.log(budget.delta))
    assert all(b < a for a, b in zip([1.0, *deltas], deltas, strict=False))
    assert deltas[0] == pytest.approx(1 - LR, abs=1e-9)
    assert deltas == pytest.approx(reference_adam(1.0, [100.0] * 20, d), abs=1e-12)


def test_mixed_stream_matches_torch_adam():
    stream = [0.0, 0.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0]
    gamma, window, d = 0.9, 4, 2.0
    env, budget = scripted([[c] for c in stream], gamma=gamma, window=window, q_cost_limit=d)
    td = env.rand_action(env.reset())
    cbars, got = [], []
    for k in range(len(stream)):
        td = env.step(td)
        recent = stream[max(0, k + 1 - window) : k + 1]
        cbars.append(sum(recent) / len(recent) / (1 - gamma))
        got.append(math.log(budget.delta))
        assert budget.recent_cost == pytest.approx(cbars[-1])
    assert got == pytest.approx(reference_adam(1.0, cbars, d), abs=1e-12)


def test_batched_step_takes_b_adam_steps_with_the_same_cbar():
    gamma, d = 0.99, 2.5
    env, budget = scripted([[0.0, 0.0, 0.03]], batch_size=[3], gamma=gamma, q_cost_limit=d)
    td = env.step(env.rand_action(env.reset()))
    cbar = 0.01 / (1 - gamma)  # all 3 costs are in the window before the first Adam step
    assert budget.recent_cost == pytest.approx(cbar)
    assert math.log(budget.delta) == pytest.approx(
        reference_adam(1.0, [cbar] * 3, d)[-1], abs=1e-12
    )
    assert budget._adam_t.item() == 3
    assert torch.allclose(td["next", "cox_delta"], torch.full((3, 1), budget.delta))


def test_delta_is_capped():
    env, budget = scripted([[0.0]], lr=0.05, delta_init=5.5, delta_max=6.0)
    td = env.rand_action(env.reset())
    seen = []
    for _ in range(30):
        td = env.step(td)
        seen.append(td["next", "cox_delta"].item())
        assert budget.delta <= 6.0
    assert max(seen) <= 6.0
    assert budget.delta == pytest.approx(6.0, abs=1e-12)


def test_no_update_before_any_cost_and_reset_reports_current_delta():
    env, budget = scripted([[0.0]])
    assert math.isnan(budget.recent_cost) and budget.window_fill == 0
    td = env.reset()
    assert td["cox_delta"].item() == pytest.approx(math.e)
    assert budget.delta == pytest.approx(math.e) and budget._adam_t.item() == 0
    env.step(env.rand_action(td))
    assert env.reset()["cox_delta"].item() == pytest.approx(budget.delta)
    assert budget.delta > math.e


# ---------------------------------------------------------------------------------- the window
def test_window_ring_buffer_across_a_batch():
    stream = [[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]]
    gamma = 0.5
    env, budget = scripted(stream, batch_size=[3], window=4, gamma=gamma)
    td = env.rand_action(env.reset())
    expected_means = [2.0, (3 + 4 + 5 + 6) / 4, (6 + 7 + 8 + 9) / 4]
    expected_fill = [3, 4, 4]
    expected_buffer = [[1, 2, 3, 0], [5, 6, 3, 4], [9, 6, 7, 8]]
    for mean, fill, buf in zip(expected_means, expected_fill, expected_buffer, strict=True):
        td = env.step(td)
        assert budget.window_fill == fill
        assert budget.recent_cost == pytest.approx(mean / (1 - gamma))
        assert budget._costs.tolist() == buf


def test_window_smaller_than_the_batch_keeps_the_latest():
    env, budget = scripted([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], batch_size=[3], window=2, gamma=0)
    td = env.step(env.rand_action(env.reset()))
    assert budget.window_fill == 2 and budget.recent_cost == pytest.approx(2.5)
    env.step(td)
    assert budget.recent_cost == pytest.approx(5.5)
    # Next write position after 6 pushes into 2 slots: 0; the newest (6) went to slot 1.
    assert budget._costs.tolist() == [5.0, 6.0] and budget._next.item() == 0


# ------------------------------------------------------------------------------------- specs
@pytest.mark.parametrize("num_envs", [1, 8])
def test_spec_entry_like_the_reward(num_envs):
    env = make_env("ToyHazard-v0", num_envs=num_envs, seed=0)
    env.append_transform(CostRecentBudget(q_cost_limit=2.0, gamma=0.99))
    spec = env.observation_spec["cox_delta"]
    assert spec.dtype == torch.float32
    assert spec.shape == env.full_reward_spec["reward"].shape
    check_env_specs(env)
    td = env.rollout(3)
    assert td["next", "cox_delta"].dtype == torch.float32
    assert td["next", "cox_delta"].shape == td["next", "reward"].shape
    assert td["cox_delta"].shape == td["next", "reward"].shape


# ------------------------------------------------------------------------------------ frozen
def test_frozen_keeps_delta_and_unfreeze_resumes():
    env, budget = scripted([[0.0]], frozen=True)
    td = env.rand_action(env.reset())
    for _ in range(5):
        td = env.step(td)
    assert budget.delta == math.exp(1.0) and budget._adam_t.item() == 0
    assert budget.window_fill == 5  # the window still tracks costs
    assert td["next", "cox_delta"].item() == pytest.approx(math.e)
    budget.unfreeze()
    td = env.step(td)
    assert math.log(budget.delta) == pytest.approx(1 + LR, abs=1e-9)
    budget.freeze()
    before = budget.delta
    env.step(td)
    assert budget.delta == before


# ------------------------------------------------------------------------------- checkpointing
def test_state_dict_round_trip_continues_identically():
    stream = [[0.0, 1.0], [0.0, 0.0], [0.5, 0.0], [1.0, 1.0], [0.0, 0.0]]
    kwargs = {"window": 3, "gamma": 0.9, "q_cost_limit": 1.0, "lr": 1e-2}
    env, budget = scripted(stream, batch_size=[2], **kwargs)
    td = env.rand_action(env.reset())
    for _ in range(4):
        td = env.step(td)
    state = budget.state_dict()
    assert {"_costs", "_fill", "_next", "_log_delta", "_adam_m", "_adam_v", "_adam_t"} <= set(state)

    env2, restored = scripted(stream, batch_size=[2], **kwargs)
    restored.load_state_dict(state)
    env2.base_env.k = env.base_env.k  # same position in the cost stream
    env3, fresh = scripted(stream, batch_size=[2], **kwargs)
    env3.base_env.k = env.base_env.k
    td2, td3 = env2.rand_action(env2.reset()), env3.rand_action(env3.reset())
    assert restored.delta == budget.delta and restored.recent_cost == budget.recent_cost
    for _ in range(6):
        td, td2, td3 = env.step(td), env2.step(td2), env3.step(td3)
        assert restored.delta == budget.delta
        assert torch.equal(td["next", "cox_delta"], td2["next", "cox_delta"])
    assert fresh.delta != budget.delta  # without the state it would not continue the same way


def test_clone_has_independent_state():
    env, budget = scripted([[0.0]])
    env.step(env.rand_action(env.reset()))
    copy = budget.clone()
    env.step(env.rand_action(env.reset()))
    assert copy.window_fill == 1 and budget.window_fill == 2


# ------------------------------------------------------------------------------------ errors
def test_missing_cost_raises_keyerror():
    env = TransformedEnv(
        ScriptedCostEnv([[0.0]], with_cost=False),
        CostRecentBudget(q_cost_limit=1.0, gamma=0.9),
    )
    with pytest.raises(KeyError, match="cost"):
        env.observation_spec  # noqa: B018
    budget = CostRecentBudget(q_cost_limit=1.0, gamma=0.9)
    with pytest.raises(KeyError, match="cost"):
        budget._step(TensorDict({}, []), TensorDict({"reward": torch.zeros(1)}, []))


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"q_cost_limit": -1.0}, "q_cost_limit"),
        ({"q_cost_limit": float("nan")}, "q_cost_limit"),
        ({"gamma": 1.0}, "gamma"),
        ({"gamma": -0.1}, "gamma"),
        ({"window": 0}, "window"),
        ({"window": 2.5}, "window"),
        ({"lr": 0.0}, "lr"),
        ({"delta_init": 0.0}, "delta_init"),
        ({"delta_init": 7.0}, "delta_init"),
        ({"delta_max": -1.0}, "delta_max"),
        ({"frozen": "yes"}, "frozen"),
        ({"eps": 0.0}, "eps"),
        ({"betas": (1.0, 0.999)}, "betas"),
    ],
)
def test_bad_arguments(kwargs, name):
    full = {"q_cost_limit": 1.0, "gamma": 0.99, **kwargs}
    with pytest.raises(ValueError, match=name):
        CostRecentBudget(**full)


def test_limit_and_gamma_are_required():
    with pytest.raises(TypeError):
        CostRecentBudget(gamma=0.99)
    with pytest.raises(TypeError):
        CostRecentBudget(q_cost_limit=1.0)


# ------------------------------------------------------------------------------ batched envs
@pytest.mark.parametrize("parallel", [False, True])
def test_outer_transform_of_batched_copies(parallel):
    env = make_env("SafetyHopperVelocity-v1", num_envs=2, parallel=parallel, seed=0)
    try:
        assert isinstance(env.base_env, ParallelEnv if parallel else SerialEnv)
        budget = CostRecentBudget(q_cost_limit=2.5, gamma=0.99, frozen=False)
        env.append_transform(budget)
        td = env.reset()
        assert td["cox_delta"].shape == (2, 1)
        costs = []
        for k in range(3):
            td = env.step(env.rand_action(td))
            assert budget.window_fill == 2 * (k + 1)
            assert td["next", "cox_delta"].shape == (2, 1)
            costs.append(td["next", "cost"])
            td = td["next"].clone()
        cbar = torch.cat(costs).double().mean().item() / (1 - 0.99)
        assert budget.recent_cost == pytest.approx(cbar)
        assert budget._adam_t.item() == 6
    finally:
        env.close()


def test_inside_a_collector():
    env = make_env("ToyHazard-v0", num_envs=4, seed=0)
    budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=20, frozen=False)
    env.append_transform(budget)
    collector = Collector(env, None, frames_per_batch=8, total_frames=24)
    frames = 0
    try:
        for data in collector:
            frames += data.numel()
            assert ("next", "cox_delta") in data.keys(True)
            assert data["next", "cox_delta"].dtype == torch.float32
            assert budget.window_fill == min(20, frames)
        assert data["next", "cox_delta"][:, -1].flatten().tolist() == pytest.approx(
            [budget.delta] * 4, rel=1e-6
        )
    finally:
        collector.shutdown()
    assert frames == 24
    assert budget.delta != pytest.approx(math.e, abs=1e-6)


# ----------------------------------------------------------------------- frozen outside training
def test_created_frozen_spec_check_and_rollout_do_not_move_delta():
    env = make_env("ToyHazard-v0", num_envs=2, seed=0)
    budget = CostRecentBudget(q_cost_limit=0.0, gamma=0.99, window=16)  # every cost is over d
    env.append_transform(budget)
    check_env_specs(env)
    env.rollout(20)
    assert budget.frozen and budget.delta == math.e and budget._adam_t.item() == 0
    assert budget.window_fill == 16  # the window still records the costs


def test_unfreeze_after_keeps_delta_at_init_through_the_warmup():
    # 5 "warm-up" transitions of 2 envs (10), then adaptation from transition 11 on.
    env, budget = scripted([[0.0, 0.0]], batch_size=[2], frozen=True, unfreeze_after=10)
    td = env.rand_action(env.reset())
    for _ in range(5):
        td = env.step(td)
        assert budget.delta == math.e and td["next", "cox_delta"].eq(
            torch.tensor(math.e, dtype=torch.float32)).all()
    assert budget.frozen and budget.collected == 10 and budget._adam_t.item() == 0
    td = env.step(td)  # transitions 11 and 12: two Adam steps, as an unfrozen budget would take
    assert not budget.frozen and budget._adam_t.item() == 2
    assert math.log(budget.delta) == pytest.approx(
        reference_adam(1.0, [0.0, 0.0], 2.5)[-1], abs=1e-12)


def test_unfreeze_after_inside_a_batch_counts_only_the_transitions_after_it():
    env, budget = scripted([[0.0, 0.0, 0.0]], batch_size=[3], frozen=True, unfreeze_after=4)
    td = env.rand_action(env.reset())
    env.step(td)  # transitions 1-3
    assert budget._adam_t.item() == 0
    env.step(td)  # transitions 4-6: 5 and 6 are adapted
    assert budget._adam_t.item() == 2


def test_unfreeze_after_survives_a_checkpoint():
    env, budget = scripted([[0.0]], frozen=True, unfreeze_after=3)
    td = env.rand_action(env.reset())
    for _ in range(2):
        td = env.step(td)
    env2, restored = scripted([[0.0]], frozen=True, unfreeze_after=3)
    restored.load_state_dict(budget.state_dict())
    td2 = env2.rand_action(env2.reset())
    for _ in range(3):
        td, td2 = env.step(td), env2.step(td2)
        assert restored.delta == budget.delta
    assert restored._adam_t.item() == budget._adam_t.item() == 2


def test_freeze_cancels_unfreeze_after():
    env, budget = scripted([[0.0]], frozen=True, unfreeze_after=1)
    budget.freeze()
    td = env.rand_action(env.reset())
    for _ in range(3):
        td = env.step(td)
    assert budget.delta == math.e and budget.unfreeze_after is None


def test_step_every_takes_one_step_per_k_transitions():
    env, budget = scripted([[0.0]], step_every=2)
    td = env.rand_action(env.reset())
    for _ in range(5):
        td = env.step(td)
    assert budget._adam_t.item() == 2  # transitions 2 and 4
    assert math.log(budget.delta) == pytest.approx(
        reference_adam(1.0, [0.0, 0.0], 2.5)[-1], abs=1e-12)


def test_linear_parametrization_with_its_own_target_matches_torch_adam():
    # The navigation setting: Adam on δ itself, loss δ (c̄ − 2.5), clamp [0.05, 6], init 4.
    gamma, lr, target = 0.975, 5e-4, 2.5
    env, budget = scripted(
        [[0.1]], gamma=gamma, lr=lr, q_cost_limit=1.0, target=target, parametrization="linear",
        delta_init=4.0, delta_min=0.05, delta_max=6.0)
    td = env.rand_action(env.reset())
    param = torch.tensor(4.0, dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([param], lr=lr, betas=(B1, B2), eps=EPS)
    cbar = 0.1 / (1 - gamma)  # = 40 x the mean cost, as the authors' recent cost
    for _ in range(10):
        td = env.step(td)
        opt.zero_grad()
        (param * (cbar - target)).backward()
        opt.step()
        with torch.no_grad():
            param.clamp_(0.05, 6.0)
        assert budget.delta == pytest.approx(param.item(), rel=1e-12)
    assert budget.delta < 4.0  # c̄ = 4 > 2.5: δ shrinks


def test_linear_delta_clamps_at_delta_min():
    env, budget = scripted([[1.0]], lr=0.5, parametrization="linear", delta_init=0.2,
                           delta_min=0.05, delta_max=6.0)
    td = env.rand_action(env.reset())
    for _ in range(5):
        td = env.step(td)
    assert budget.delta == pytest.approx(0.05, rel=1e-12)


@pytest.mark.parametrize("delta_min", [0.2, 0.0])
def test_log_delta_floor_is_delta_min_itself(delta_min):
    # Over budget (c̄ = 100 > d) with lr 3: Adam's first step moves log δ by exactly lr (m̂ = g,
    # v̂ = g²), from log δ = 1 to 1 − 3 = −2, i.e. δ = e^-2 = 0.1353. The floor is on δ: a
    # delta_min of 0.2 clamps log δ at log 0.2 (δ = 0.2); with delta_min = 0 there is none. A
    # floor applied to log δ itself would keep log δ >= 0.2 (or >= 0), i.e. δ >= 1.22 (or 1).
    env, budget = scripted([[1.0]], lr=3.0, delta_min=delta_min)
    td = env.rand_action(env.reset())
    env.step(td)
    assert budget.delta == pytest.approx(max(delta_min, math.exp(-2.0)), rel=1e-9)  # Adam eps
    assert budget.delta < 1.0


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"parametrization": "exp"}, "parametrization"),
        ({"parametrization": "linear", "delta_min": 0.0}, "delta_min"),
        ({"delta_min": 6.0}, "delta_min"),
        ({"delta_min": 3.0, "delta_init": 2.0}, "delta_init"),
        ({"target": -1.0}, "target"),
        ({"step_every": 0}, "step_every"),
        ({"unfreeze_after": -1}, "unfreeze_after"),
    ],
)
def test_bad_new_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        CostRecentBudget(q_cost_limit=1.0, gamma=0.99, **kwargs)


def test_state_dict_keys_and_dtypes_are_the_checkpoint_format():
    # Checkpoints written before the update rule moved to transforms/delta_adaptation.py hold
    # the first eight entries; a renamed or re-homed buffer would break loading them. The
    # schedule (frozen, unfreeze_after) came after them.
    state = CostRecentBudget(q_cost_limit=1.0, gamma=0.9, window=5).state_dict()
    f64, i64 = torch.float64, torch.int64
    assert {k: (tuple(v.shape), v.dtype) for k, v in state.items()} == {
        "_costs": ((5,), f64), "_fill": ((), i64), "_next": ((), i64),
        "_log_delta": ((), f64), "_adam_m": ((), f64), "_adam_v": ((), f64),
        "_adam_t": ((), i64), "_collected": ((), i64),
        "_frozen": ((), torch.bool), "_unfreeze_after": ((), i64),
    }
    assert list(state) == ["_costs", "_fill", "_next", "_log_delta", "_adam_m", "_adam_v",
                           "_adam_t", "_collected", "_frozen", "_unfreeze_after"]
    assert state["_frozen"].item() is True and state["_unfreeze_after"].item() == -1


# ---------------------------------------------------------------- the schedule is state
def test_unfrozen_budget_round_trips_its_schedule():
    env, budget = scripted([[0.0]], frozen=True)
    budget.unfreeze()
    td = env.rand_action(env.reset())
    for _ in range(3):
        td = env.step(td)
    env2, restored = scripted([[0.0]], frozen=True)  # a fresh budget, created frozen
    restored.load_state_dict(budget.state_dict())
    assert not restored.frozen and restored.unfreeze_after is None
    td2 = env2.rand_action(env2.reset())
    for _ in range(3):
        td, td2 = env.step(td), env2.step(td2)
        assert restored.delta == budget.delta
    assert restored._adam_t.item() == budget._adam_t.item() == 6


def test_freeze_after_the_unfreeze_point_survives_a_checkpoint():
    # Frozen on purpose after adapting: a budget built with the same unfreeze_after and loaded
    # from its state stays frozen (it does not unfreeze again at the next transition).
    env, budget = scripted([[0.0]], frozen=True, unfreeze_after=1)
    td = env.rand_action(env.reset())
    for _ in range(3):
        td = env.step(td)
    budget.freeze()
    env2, restored = scripted([[0.0]], frozen=True, unfreeze_after=1)
    restored.load_state_dict(budget.state_dict())
    assert restored.frozen and restored.unfreeze_after is None
    before = restored.delta
    td2 = env2.rand_action(env2.reset())
    for _ in range(3):
        td2 = env2.step(td2)
    assert restored.delta == before and restored._adam_t.item() == 2


def test_a_state_dict_without_the_schedule_is_refused():
    # The schedule (frozen, unfreeze_after) is state: a state dict lacking it is incomplete.
    env, budget = scripted([[0.0]], frozen=True, unfreeze_after=2)
    td = env.rand_action(env.reset())
    for _ in range(3):
        td = env.step(td)
    partial = {k: v for k, v in budget.state_dict().items()
               if k not in ("_frozen", "_unfreeze_after")}
    _, restored = scripted([[0.0]], frozen=True, unfreeze_after=2)
    with pytest.raises(RuntimeError, match=r"Missing key\(s\).*_frozen.*_unfreeze_after"):
        restored.load_state_dict(partial)


# --------------------------------------------------------------- a budget nothing unfreezes
def _frozen_warnings(record):
    return [w for w in record if type(w.message).__name__ == "FrozenBudgetWarning"]


def test_budget_that_nothing_unfreezes_warns_once_naming_the_fixes():
    # Created frozen (the default) with no unfreeze_after and never unfrozen: δ would stay at
    # e for a whole run. Once max(window, 1000) transitions have gone by it says so, once.
    budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=1500)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        budget.observe(torch.zeros(1499))
        assert _frozen_warnings(record) == []
        budget.observe(torch.zeros(1))
        budget.observe(torch.zeros(5000))
    [warning] = _frozen_warnings(record)
    assert issubclass(warning.category, UserWarning)
    text = str(warning.message)
    assert "1500 collected transitions while frozen" in text
    for fix in ("unfreeze_after=", ".unfreeze()", "make_collector(budget=)", ".freeze()"):
        assert fix in text
    assert budget.delta == math.e


def test_a_small_window_warns_after_1000_transitions():
    budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        budget.observe(torch.zeros(999))
        assert _frozen_warnings(record) == []
        budget.observe(torch.zeros(1))
    assert len(_frozen_warnings(record)) == 1


@pytest.mark.parametrize("how", ["unfreeze_after", "freeze", "unfreeze"])
def test_no_frozen_warning_with_a_schedule_or_a_deliberate_freeze(how):
    kwargs = {"unfreeze_after": 10**6} if how == "unfreeze_after" else {}
    budget = CostRecentBudget(q_cost_limit=2.0, gamma=0.99, window=8, **kwargs)
    if how in ("freeze", "unfreeze"):
        getattr(budget, how)()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        budget.observe(torch.zeros(3000))
    assert budget.frozen == (how != "unfreeze")


# ------------------------------------------------------------- the update: torch.optim.Adam
def test_observe_is_torch_adam_and_reads_nothing_back_to_the_host(monkeypatch):
    budget = CostRecentBudget(q_cost_limit=2.5, gamma=0.99, window=16, lr=LR, frozen=False)
    budget.observe(torch.zeros(3))  # builds the optimizer
    reads, steps = [], []
    item, tolist, step = torch.Tensor.item, torch.Tensor.tolist, torch.optim.Adam.step

    def counted(original, name):
        def read(self, *args, **kwargs):
            caller = sys._getframe(1).f_code.co_filename
            if "coxq_torchrl" in caller:
                reads.append((name, caller))
            return original(self, *args, **kwargs)
        return read

    def counted_step(self, *args, **kwargs):
        steps.append(self)
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.Tensor, "item", counted(item, "item"))
    monkeypatch.setattr(torch.Tensor, "tolist", counted(tolist, "tolist"))
    monkeypatch.setattr(torch.optim.Adam, "step", counted_step)
    for _ in range(4):
        budget.observe(torch.tensor([0.0, 0.25, 0.0, 0.0, 0.5]))
    assert reads == []
    assert len(steps) == 20 and len({id(s) for s in steps}) == 1  # one optimizer, 1 step each
    monkeypatch.undo()
    cbars, window = [], [0.0] * 3
    for _ in range(4):
        window = (window + [0.0, 0.25, 0.0, 0.0, 0.5])[-16:]
        cbars += [sum(window) / len(window) / (1 - 0.99)] * 5
    expected = reference_adam(1.0, [0.0] * 3 + cbars, 2.5)[-1]
    assert math.log(budget.delta) == pytest.approx(expected, abs=1e-12)


def test_the_env_step_reads_nothing_back_to_the_host(monkeypatch):
    env, budget = scripted([[0.0, 0.5]], batch_size=[2])
    td = env.step(env.rand_action(env.reset()))
    reads = []
    item = torch.Tensor.item

    def read(self, *args, **kwargs):
        if "coxq_torchrl" in sys._getframe(1).f_code.co_filename:
            reads.append(sys._getframe(1).f_code.co_name)
        return item(self, *args, **kwargs)

    monkeypatch.setattr(torch.Tensor, "item", read)
    for _ in range(3):
        td = env.step(td)
    assert reads == []
