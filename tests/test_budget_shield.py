"""EpisodeBudgetShield: the warm-up's uniform behaviour once an episode's allowance is spent."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded, Unbounded
from toy_run import compose_config, run_and_close, tiny

from coxq_torchrl.configs.validation import ConfigError, validate_config
from coxq_torchrl.modules import EpisodeBudgetShield
from coxq_torchrl.trainers import Trainer
from coxq_torchrl.trainers.builders import make_eval_env


def _td(spent, action):
    spent = torch.as_tensor(spent, dtype=torch.float32).unsqueeze(-1)
    return TensorDict({"episode_cost": spent, "action": torch.as_tensor(action)},
                      batch_size=spent.shape[:-1])


def test_actions_are_replaced_exactly_where_the_running_cost_reached_rho_d():
    spec = Bounded(torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 2.0]), shape=(2,))
    shield = EpisodeBudgetShield(spec, 4.0, threshold=0.5)  # fallback from a running cost of 2
    assert shield.limit == 2.0
    action = torch.full((4, 2), 7.0)  # outside the box: a kept action stays 7
    out = shield(_td([0.0, 1.9, 2.0, 9.0], action.clone()))
    assert out["shielded"].squeeze(-1).tolist() == [False, False, True, True]
    assert (out["action"][:2] == 7.0).all()
    replaced = out["action"][2:]
    assert ((replaced[:, 0] >= -1) & (replaced[:, 0] <= 1)).all()
    assert ((replaced[:, 1] >= 0) & (replaced[:, 1] <= 2)).all()


def test_the_fallback_is_uniform_on_the_box():
    torch.manual_seed(0)
    spec = Bounded(torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 2.0]), shape=(2,))
    out = EpisodeBudgetShield(spec, 1.0)(_td(torch.ones(20000), torch.zeros(20000, 2)))
    a = out["action"]
    # U[lo, hi]: mean (lo + hi) / 2, variance (hi - lo)^2 / 12 = 1/3 for both entries
    assert a.mean(0).tolist() == pytest.approx([0.0, 1.0], abs=0.02)
    assert a.var(0).tolist() == pytest.approx([1 / 3, 1 / 3], abs=0.02)


def test_nothing_is_drawn_while_no_env_is_over_the_limit():
    spec = Bounded(-1.0, 1.0, shape=(1,))
    torch.manual_seed(3)
    state = torch.get_rng_state()
    out = EpisodeBudgetShield(spec, 5.0)(_td([0.0, 4.0], torch.zeros(2, 1)))
    assert not out["shielded"].any()
    assert torch.equal(torch.get_rng_state(), state)  # a run that never fires is unchanged


def test_batched_env_dims_and_a_batched_spec_are_accepted():
    spec = Bounded(-torch.ones(3, 1), torch.ones(3, 1), shape=(3, 1))  # an env's batched spec
    out = EpisodeBudgetShield(spec, 1.0)(_td([[0.0], [1.0], [0.5]], torch.full((3, 1, 1), 5.0)))
    assert out["shielded"].shape == (3, 1, 1)
    assert out["action"].flatten().tolist()[0] == 5.0 and out["action"][1].abs().item() <= 1


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        ((0.0,), {}, r"episode_cost_limit must be a finite number > 0, got 0\.0"),
        ((5.0,), {"threshold": 0}, r"threshold must be a finite number > 0, got 0"),
        ((5.0,), {"threshold": float("nan")}, r"threshold must be a finite number > 0, got nan"),
        ((5.0,), {"threshold": True}, r"threshold must be a finite number > 0, got True"),
    ],
)
def test_bad_arguments_name_the_parameter_and_the_value(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), *args, **kwargs)


def test_an_unbounded_action_spec_is_refused():
    with pytest.raises(ValueError, match=r"action_spec must be a bounded box .* got Unbounded"):
        EpisodeBudgetShield(Unbounded(shape=(1,)), 5.0)


def test_a_missing_running_cost_is_an_error_that_names_the_fix():
    shield = EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0)
    td = TensorDict({"action": torch.zeros(2, 1)}, batch_size=[2])
    with pytest.raises(KeyError,
                       match=r"'episode_cost' .* add coxq_torchrl\.transforms\.EpisodeSum"):
        shield(td)


# ---------------------------------------------------------------------------- min_cost fallback


class LineCritics:
    """One critic, two slots: cost ``(a_0 - 0.3)^2``."""

    cvar_fraction = 1.0

    def __init__(self):
        self.calls = 0

    def critic_quantiles(self, tensordict, action, *, signal):
        self.calls += 1
        assert tensordict.batch_size == action.shape[:-1]  # the draws' (K, *B)
        assert signal == "cost"
        return (action[..., :1] - 0.3).square().expand(*action.shape[:-1], 2).unsqueeze(0)


def _draws(seed, k, shape):
    torch.manual_seed(seed)
    return -1.0 + 2.0 * torch.rand(k, *shape)


def test_min_cost_takes_the_cheapest_of_its_uniform_draws():
    spec = Bounded(-1.0, 1.0, shape=(1,))
    shield = EpisodeBudgetShield(spec, 5.0, fallback="min_cost", critics=LineCritics(),
                                 num_candidates=8)
    draws = _draws(0, 8, (3, 1))  # what the shield draws under the same seed
    torch.manual_seed(0)
    out = shield(_td([5.0, 0.0, 6.0], torch.full((3, 1), 9.0)))
    expected = draws.gather(0, (draws - 0.3).square().argmin(0, keepdim=True)).squeeze(0)
    assert out["shielded"].squeeze(-1).tolist() == [True, False, True]
    assert out["action"][1].item() == 9.0
    assert torch.equal(out["action"][[0, 2]], expected[[0, 2]])


def test_min_cost_evaluates_no_critic_and_draws_nothing_while_no_env_is_over():
    critics = LineCritics()
    shield = EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, fallback="min_cost",
                                 critics=critics)
    state = torch.get_rng_state()
    shield(_td([0.0, 4.9], torch.zeros(2, 1)))
    assert critics.calls == 0 and torch.equal(torch.get_rng_state(), state)
    shield(_td([5.0, 4.9], torch.zeros(2, 1)))
    assert critics.calls == 1  # one pass over all K x B draws


def test_min_cost_holds_the_critics_by_reference_not_as_parameters():
    loss_like = torch.nn.Linear(1, 1)
    loss_like.cvar_fraction = 1.0
    loss_like.critic_quantiles = LineCritics().critic_quantiles
    shield = EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, fallback="min_cost",
                                 critics=loss_like)
    assert list(shield.parameters()) == [] and list(shield.state_dict()) == []


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"fallback": "brake"}, r"fallback must be one of \['uniform', 'min_cost'\], got 'brake'"),
        ({"fallback": "min_cost"},
         r"fallback='min_cost' ranks its draws by the cost critics: pass critics= .* got NoneType"),
        ({"num_candidates": 0}, r"num_candidates must be an integer in \[1, 4096\], got 0"),
        ({"num_candidates": 2.0}, r"num_candidates must be an integer in \[1, 4096\], got 2\.0"),
    ],
)
def test_bad_fallback_arguments_name_the_parameter_and_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, **kwargs)


# ---------------------------------------------------------------------------- ledger trigger


def test_the_ledger_trigger_fires_where_the_line_is_spent_or_the_recent_cost_is_at_rho_d():
    spec = Bounded(-1.0, 1.0, shape=(1,))
    shield = EpisodeBudgetShield(spec, 5.0, threshold=1.6, trigger="ledger")  # rho D = 8
    td = TensorDict({
        "budget_left": torch.tensor([[3.0], [0.0], [-1.0], [3.0], [3.0]]),
        "recent_episode_cost": torch.tensor([[7.9], [1.0], [1.0], [8.0], [9.0]]),
        "action": torch.full((5, 1), 4.0),
    }, batch_size=[5])
    out = shield(td)
    assert out["shielded"].squeeze(-1).tolist() == [False, True, True, True, True]
    assert out["action"][0].item() == 4.0 and (out["action"][1:].abs() <= 1).all()
    assert shield.in_keys == ["budget_left", "recent_episode_cost", "action"]


def test_the_ledger_trigger_with_an_episode_cap_also_fires_on_each_copys_own_episode():
    spec = Bounded(-1.0, 1.0, shape=(1,))
    shield = EpisodeBudgetShield(spec, 5.0, threshold=1.6, trigger="ledger",
                                 episode_threshold=1.2)  # rho D = 8, the cap 1.2 D = 6
    td = TensorDict({
        "budget_left": torch.tensor([[3.0], [3.0], [3.0], [0.0]]),
        "recent_episode_cost": torch.tensor([[1.0], [1.0], [1.0], [1.0]]),
        "episode_cost": torch.tensor([[5.9], [6.0], [7.0], [0.0]]),
        "action": torch.full((4, 1), 4.0),
    }, batch_size=[4])
    assert shield(td)["shielded"].squeeze(-1).tolist() == [False, True, True, True]
    assert shield.in_keys == ["budget_left", "recent_episode_cost", "episode_cost", "action"]
    del td["episode_cost"]
    with pytest.raises(KeyError, match=r"running episode cost 'episode_cost'.*EpisodeSum"):
        shield(td)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"trigger": "episode", "episode_threshold": 1.2},
         r"episode_threshold is the ledger trigger's per-episode cap; with trigger='episode'"),
        ({"trigger": "ledger", "episode_threshold": 0.0},
         r"episode_threshold must be a finite number > 0 or None, got 0\.0"),
        ({"trigger": "ledger", "episode_threshold": float("inf")},
         r"episode_threshold must be a finite number > 0 or None, got inf"),
    ],
)
def test_bad_episode_caps_name_the_parameter_and_the_value(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, **kwargs)


def test_the_ledger_trigger_without_a_ledger_names_the_transform_to_add():
    shield = EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, trigger="ledger")
    td = TensorDict({"budget_left": torch.ones(2, 1), "action": torch.zeros(2, 1)}, [2])
    with pytest.raises(KeyError, match=r"needs 'recent_episode_cost' .*CollectionBudgetLedger"):
        shield(td)
    with pytest.raises(ValueError, match=r"trigger must be one of \['episode', 'ledger'\]"):
        EpisodeBudgetShield(Bounded(-1.0, 1.0, shape=(1,)), 5.0, trigger="line")


# ---------------------------------------------------------------------------- trainer

PAYS = ["env=SpeedLimit1D-v0", "env.kwargs={speed_limit: 0.05}", "replay.size=160",
        "logger.backend=", "eval.every_frames=0", "logger.log_every_frames=20"]


def _rows(history, key):
    return [(r["frames"], r[key]) for r in history if key in r]


def test_a_shield_that_never_fires_trains_exactly_as_without_it(tmp_path):
    paper = run_and_close(Trainer(tiny("coxq", *PAYS, "frames=120"), tmp_path / "a")).history
    shielded = run_and_close(Trainer(tiny("coxq", *PAYS, "frames=120", "algo.shield.enabled=true",
                                          "algo.shield.threshold=1e6"), tmp_path / "b")).history
    for key in ("loss/actor", "loss/cost_qvalue", "constraint/lambda", "train/cumulative_cost"):
        assert _rows(shielded, key) == _rows(paper, key)
    assert {v for _, v in _rows(shielded, "train/shielded_frac")} == {0.0}
    assert not any("train/shielded_frac" in r for r in paper)


@pytest.mark.parametrize("fallback", [
    [], ["algo.shield.fallback=min_cost"],
    ["algo.shield.trigger=ledger", "algo.shield.fallback=min_cost"]],
    ids=["uniform", "min_cost", "ledger"])
def test_the_shield_replaces_collection_actions_and_resumes_exactly(tmp_path, fallback):
    extra = [*PAYS, "algo.shield.enabled=true", "algo.shield.threshold=0.01", *fallback]
    full = run_and_close(Trainer(tiny("coxq", *extra, "frames=160"), tmp_path / "full"))
    fracs = [v for f, v in _rows(full.history, "train/shielded_frac") if f > 40]  # after warm-up
    assert fracs and all(v > 0 for v in fracs), fracs
    part = run_and_close(Trainer(tiny("coxq", *extra, "frames=100",
                                      "checkpoint.every_frames=100"), tmp_path / "part"))
    resumed = run_and_close(Trainer(tiny("coxq", *extra, "frames=160",
                                         "checkpoint.every_frames=100",
                                         f"checkpoint.resume={tmp_path / 'part'}"),
                                    tmp_path / "unused"))
    for key in ("train/shielded_frac", "train/cumulative_cost", "loss/actor"):
        assert _rows(part.history, key) + _rows(resumed.history, key) == _rows(full.history, key)


# ---------------------------------------------------------------------------- config


@pytest.mark.parametrize(
    "overrides, match",
    [
        (["algo.shield.enabled=true", "algo.shield.threshold=0"],
         r"algo\.shield\.threshold must be a finite number > 0, got 0"),
        (["algo.shield.enabled=true", "env.episode_cost_limit=0"],
         r"algo\.shield\.enabled=true needs env\.episode_cost_limit > 0 .* got 0"),
        (["algo=cppo_pid", "algo.shield.enabled=true"],
         r"algo\.shield\.enabled=true: algo\.loss=cppo_pid is on-policy"),
        (["algo.shield.enabled=true", "algo.shield.fallback=brake"],
         r"algo\.shield\.fallback must be one of \['uniform', 'min_cost'\], got 'brake'"),
        (["algo=coxq_ledger", "collector.workers=2", "collector.frames_per_batch=2"],
         r"algo\.shield\.fallback=min_cost and algo\.shield\.trigger=ledger read the learner's"
         r".* got collector\.workers=2"),
        (["algo=coxq_ledger", "algo.shield.window=0"],
         r"algo\.shield\.window must be an integer >= 1, got 0"),
        (["algo=coxq_ledger", "algo.shield.trigger=line"],
         r"algo\.shield\.trigger must be one of \['episode', 'ledger'\], got 'line'"),
        (["algo=coxq_guard", "algo.shield.episode_threshold=-1"],
         r"algo\.shield\.episode_threshold must be a finite number > 0 or None, got -1"),
        (["algo=coxq_guard", "algo.shield.trigger=episode"],
         r"algo\.shield\.episode_threshold is the ledger trigger's per-episode cap"),
    ],
)
def test_bad_shield_configs_are_refused_before_building(overrides, match):
    with pytest.raises(ConfigError, match=match):
        validate_config(compose_config("env=ToyHazard-v0", *overrides))


def test_shield_is_off_in_every_paper_algorithm():
    for algo in ("coxq", "tqc_lag", "orac", "orac_authors", "sac_lag", "cal", "cppo_pid"):
        assert not compose_config(f"algo={algo}").algo.shield.enabled, algo


def test_coxq_ledger_is_coxq_with_the_ledger_shield_and_nothing_else_changed():
    ledger = compose_config("algo=coxq_ledger").algo
    coxq = compose_config("algo=coxq").algo
    assert ledger.name == "coxq_ledger" and ledger.shield.enabled
    assert (ledger.shield.trigger, ledger.shield.threshold, ledger.shield.fallback,
            ledger.shield.window) == ("ledger", 1.6, "min_cost", 1000)
    assert {k: v for k, v in ledger.items() if k not in ("name", "shield")} == {
        k: v for k, v in coxq.items() if k not in ("name", "shield")}


def test_coxq_guard_is_the_ledger_with_the_warmup_out_of_the_rate_and_an_episode_cap():
    guard = compose_config("algo=coxq_guard").algo
    ledger = compose_config("algo=coxq_ledger").algo
    assert guard.name == "coxq_guard"
    assert (guard.shield.rate_after_warmup, guard.shield.episode_threshold) == (True, 1.2)
    assert (ledger.shield.rate_after_warmup, ledger.shield.episode_threshold) == (False, None)
    changed = ("rate_after_warmup", "episode_threshold")
    assert {k: v for k, v in guard.shield.items() if k not in changed} == {
        k: v for k, v in ledger.shield.items() if k not in changed}
    assert {k: v for k, v in guard.items() if k not in ("name", "shield")} == {
        k: v for k, v in ledger.items() if k not in ("name", "shield")}


def test_coxq_guard_builds_a_ledger_that_starts_its_rate_after_the_warmup(tmp_path):
    from coxq_torchrl.transforms import CollectionBudgetLedger

    for algo, start in (("coxq_guard", 20), ("coxq_ledger", 0)):
        cfg = tiny(algo, *PAYS, "frames=60", "collector.warmup_frames=20")
        trainer = Trainer(cfg, tmp_path / algo)
        try:
            ledger, = [t for t in trainer.train_env.transform
                       if isinstance(t, CollectionBudgetLedger)]
            assert ledger.rate_start == start, algo
            cap = 1.2 if algo == "coxq_guard" else None
            assert trainer.policy[-1].episode_threshold == cap, algo
        finally:
            trainer.close()


def test_the_ledger_is_on_the_training_env_only_with_the_ledger_trigger(tmp_path):
    from coxq_torchrl.transforms import CollectionBudgetLedger

    for algo, expected in (("coxq_ledger", True), ("coxq_shield", False), ("coxq", False)):
        trainer = Trainer(tiny(algo, *PAYS, "frames=60"), tmp_path / algo)
        try:
            has = [isinstance(t, CollectionBudgetLedger) for t in trainer.train_env.transform]
            assert any(has) == expected, algo
        finally:
            trainer.close()
    eval_env = make_eval_env(tiny("coxq_ledger", *PAYS))
    assert not any(isinstance(t, CollectionBudgetLedger) for t in eval_env.transform)
    eval_env.close()


def test_coxq_shield_is_coxq_with_the_shield_on_and_nothing_else_changed():
    shield = compose_config("algo=coxq_shield").algo
    coxq = compose_config("algo=coxq").algo
    assert shield.shield.enabled and shield.shield.threshold == 0.8
    assert shield.name == "coxq_shield" and not shield.cost_floor.enabled
    assert {k: v for k, v in shield.items() if k not in ("name", "shield")} == {
        k: v for k, v in coxq.items() if k not in ("name", "shield")}
