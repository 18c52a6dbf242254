"""The options beyond the paper for a lagging cost critic: the cost critics' own learning rate
(``optim.lr_cost_critic``) and cost-prioritised replay (``replay.cost_priority``,
``CostPrioritizedSampler``)."""

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, RandomSampler, TensorDictReplayBuffer
from toy_run import compose_config, run_and_close, tiny

from coxq_torchrl._compat import storage_tensordict
from coxq_torchrl.collectors import CostPrioritizedSampler, make_replay_buffer
from coxq_torchrl.configs.validation import validate_config
from coxq_torchrl.trainers import ConfigError, Trainer
from coxq_torchrl.trainers.builders import make_optimizers

LRS = dict(lr_actor=1.0, lr_critic=2.0, lr_alpha=3.0, lr_lambda=4.0)


def _replay(cost, priority, batch_size=4000):
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(len(cost)), batch_size=batch_size,
                                    sampler=CostPrioritizedSampler(priority))
    n = len(cost)
    replay.extend(TensorDict({("next", "cost"): torch.as_tensor(cost).reshape(n, 1),
                              "i": torch.arange(n)}, batch_size=[n]))
    return replay


# ------------------------------------------------------------------ the cost critics' own lr


def test_lr_cost_critic_splits_the_critic_group(make_coxq_loss):
    loss = make_coxq_loss()
    joint = loss.param_groups(**LRS)
    split = loss.param_groups(**LRS, lr_cost_critic=5.0)
    assert [(g["name"], g["lr"]) for g in split] == [
        ("actor", 1.0), ("critic", 2.0), ("cost_critic", 5.0), ("lambda", 4.0), ("alpha", 3.0)
    ]
    reward = {id(p) for p in loss.qvalue_network_params.values(True, True)}
    cost = {id(p) for p in loss.cost_qvalue_network_params.values(True, True)}
    assert {id(p) for p in split[1]["params"]} == reward
    assert {id(p) for p in split[2]["params"]} == cost
    # the same parameters as the joint group, each in exactly one group
    assert {id(p) for p in joint[1]["params"]} == reward | cost
    assert reward.isdisjoint(cost)


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), float("inf"), True])
def test_lr_cost_critic_rejects_bad_values(bad, coxq_loss):
    with pytest.raises(ValueError, match=rf"lr_cost_critic must be a finite number > 0, "
                                         rf"got {bad!r}"):
        coxq_loss.param_groups(**LRS, lr_cost_critic=bad)


def test_make_optimizers_gives_the_cost_critics_their_adam(coxq_loss):
    optim = dict(lr_actor=1e-4, lr_critic=2e-4, lr_alpha=3e-4, lr_lambda=4e-4,
                 lr_cost_critic=7e-4)
    optimizers = make_optimizers({"optim": optim}, coxq_loss)
    assert list(optimizers) == ["actor", "critic", "cost_critic", "lambda", "alpha"]
    assert optimizers["cost_critic"].param_groups[0]["lr"] == 7e-4
    assert optimizers["critic"].param_groups[0]["lr"] == 2e-4
    # without the key (older configs, hand-built dicts): one critic group
    del optim["lr_cost_critic"]
    assert "cost_critic" not in make_optimizers({"optim": optim}, coxq_loss)


def _adam_steps(opt):
    return {int(s["step"].item()) for s in opt.state.values()}


def test_cost_critics_step_on_every_update_with_a_policy_delay(tmp_path):
    trainer = Trainer(tiny("coxq", "optim.lr_cost_critic=1e-3", "optim.policy_delay=2",
                           "frames=80", "logger.backend=", "eval.every_frames=0"), tmp_path)
    try:
        trainer.run()
        updates = trainer.updates
        assert updates >= 40  # UTD 1 after 40 warm-up frames
        opts = trainer.optimizers
        assert opts["cost_critic"].param_groups[0]["lr"] == 1e-3
        assert _adam_steps(opts["critic"]) == {updates}
        assert _adam_steps(opts["cost_critic"]) == {updates}
        assert _adam_steps(opts["actor"]) == {updates // 2}
    finally:
        trainer.close()


# ------------------------------------------------------------------ cost-prioritised replay


def test_costly_transitions_are_drawn_priority_times_as_often():
    cost = torch.zeros(100)
    cost[:10] = 1.0
    torch.manual_seed(0)
    drawn = torch.cat([_replay(cost, 9.0).sample()["i"] for _ in range(5)])
    # P(costly) = 9·10 / (9·10 + 90) = 0.5; standard error sqrt(0.25 / 20000) = 0.0035
    assert (drawn < 10).float().mean().item() == pytest.approx(0.5, abs=0.015)
    # within each kind, uniform: every index drawn, the costly ones about 9x as often
    counts = torch.bincount(drawn, minlength=100).float()
    assert (counts > 0).all()
    assert counts[:10].mean() / counts[10:].mean() == pytest.approx(9.0, rel=0.1)


def test_priority_below_one_undersamples_and_no_costs_is_uniform():
    cost = torch.zeros(100)
    cost[:50] = 2.0
    torch.manual_seed(1)
    drawn = _replay(cost, 0.25).sample()["i"]
    assert (drawn < 50).float().mean().item() == pytest.approx(0.2, abs=0.03)  # 0.25 / 1.25
    drawn = _replay(torch.zeros(100), 9.0).sample()["i"]
    assert (drawn < 50).float().mean().item() == pytest.approx(0.5, abs=0.03)


def test_draws_repeat_under_a_seed():
    cost = (torch.arange(50) % 7 == 0).float()
    torch.manual_seed(3)
    a = _replay(cost, 4.0, batch_size=64).sample()["i"]
    torch.manual_seed(3)
    b = _replay(cost, 4.0, batch_size=64).sample()["i"]
    assert torch.equal(a, b)


@pytest.mark.parametrize("bad", [0, -2.0, math.nan, math.inf, True, "3"])
def test_sampler_rejects_bad_priority(bad):
    with pytest.raises(ValueError, match=rf"priority must be a finite number > 0 \(1 = uniform "
                                         rf"replay\), got {bad!r}"):
        CostPrioritizedSampler(bad)


def test_sampler_names_a_missing_cost_entry():
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(8), batch_size=2,
                                    sampler=CostPrioritizedSampler(2.0))
    replay.extend(TensorDict({"obs": torch.zeros(8, 1)}, batch_size=[8]))
    with pytest.raises(KeyError, match=r"reads \('next', 'cost'\) of the stored transitions; "
                                       r"the storage holds .*'obs'"):
        replay.sample()


def test_make_replay_buffer_picks_the_sampler():
    keys = ["observation", "action", ("next", "cost")]
    assert isinstance(make_replay_buffer(10, 2, keys=keys)._sampler, RandomSampler)
    assert isinstance(make_replay_buffer(10, 2, keys=keys, cost_priority=1)._sampler,
                      RandomSampler)
    sampler = make_replay_buffer(10, 2, keys=keys, cost_priority=3.0)._sampler
    assert isinstance(sampler, CostPrioritizedSampler) and sampler.priority == 3.0
    with pytest.raises(ValueError, match=r"cost_priority=3.0 reads the stored \('next', "
                                         r"'cost'\), which is not among keys"):
        make_replay_buffer(10, 2, keys=["observation"], cost_priority=3.0)
    with pytest.raises(ValueError, match=r"priority must be a finite number > 0"):
        make_replay_buffer(10, 2, keys=keys, cost_priority=0.0)


# ------------------------------------------------------------------ config and trainer


@pytest.mark.parametrize("override, message", [
    ("replay.cost_priority=0", r"'replay.cost_priority' must be a finite number in \(0, inf\]"),
    ("optim.lr_cost_critic=-1", r"'optim.lr_cost_critic' must be null or a finite number in "
                                r"\(0, inf\]"),
])
def test_bad_remedy_values_are_config_errors(override, message):
    with pytest.raises(ConfigError, match=message):
        validate_config(compose_config(override))


@pytest.mark.parametrize("override, default", [("replay.cost_priority=2", "1.0"),
                                               ("optim.lr_cost_critic=1e-3", "null")])
def test_on_policy_refuses_the_off_policy_remedies(override, default):
    with pytest.raises(ConfigError, match=rf"{override.split('=')[0]}=.* is an option of the "
                                          rf"off-policy algorithms; .*default \({default}\)"):
        validate_config(compose_config("algo=cppo_pid", "collector.warmup_frames=0", override))


def test_prioritised_run_trains_oversamples_and_resumes_exactly(tmp_path):
    # The toy's random and early policies pay no cost, so the resume half checks the sampler's
    # draws (torch.multinomial on the checkpointed global RNG), not the weights themselves.
    common = ["replay.cost_priority=8", "replay.size=160", "logger.backend=",
              "eval.every_frames=0", "logger.log_every_frames=20"]

    def losses(history):
        return [r["loss/cost_qvalue"] for r in history if "loss/cost_qvalue" in r]

    full = Trainer(tiny("coxq", *common, "frames=160"), tmp_path / "full")
    try:
        assert isinstance(full.replay._sampler, CostPrioritizedSampler)
        expected = losses(full.run())
        # The trainer's buffer draws with the priority: mark 16 of its 160 transitions costly,
        # P(costly) = 8·16 / (8·16 + 144) = 0.47 (uniform: 0.1).
        stored = storage_tensordict(full.replay.storage)["next", "cost"]
        stored.zero_()
        stored[:16] = 1.0
        batch = torch.cat([full.replay.sample()["next", "cost"] for _ in range(100)])
        assert (batch > 0).float().mean().item() == pytest.approx(128 / 272, abs=0.03)
    finally:
        full.close()
    assert expected and all(math.isfinite(v) for v in expected)
    part = run_and_close(Trainer(tiny("coxq", *common, "frames=100",
                                      "checkpoint.every_frames=100"), tmp_path / "part"))
    resumed = run_and_close(Trainer(tiny("coxq", *common, "frames=160",
                                         "checkpoint.every_frames=100",
                                         f"checkpoint.resume={tmp_path / 'part'}"),
                                    tmp_path / "unused"))
    first, rest = losses(part.history), losses(resumed.history)
    assert first + rest == expected


def test_one_costly_transition_among_many_at_a_high_priority():
    # P(costly) = 50·1 / (50·1 + 999) = 0.0477 (rejection keeps 1/50 of the cost-free candidates)
    cost = torch.zeros(1000)
    cost[123] = 0.5
    torch.manual_seed(4)
    drawn = _replay(cost, 50.0, batch_size=20000).sample()["i"]
    assert drawn.numel() == 20000
    assert (drawn == 123).float().mean().item() == pytest.approx(50 / 1049, abs=0.005)
