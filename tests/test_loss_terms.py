"""The losses' per-term API (TorchRL's SACLoss convention), the multiplier module, optimiser
groups, the TD error for prioritized replay, and ``CostRecentBudget.from_loss``.

Hand-computed cases reuse the constant critics of ``constant_critics.py`` (its module
docstring has the small case: ``Q_r^mean = 1.875`` and ``Q_c^CVaR = 2.25`` at every action).
"""

import inspect

import pytest
import torch
from constant_critics import GAMMA, make_batch, make_loss, set_small_case
from torchrl.data import (
    LazyTensorStorage,
    TensorDictPrioritizedReplayBuffer,
    TensorDictReplayBuffer,
)
from torchrl.objectives import TQCLoss

from coxq_torchrl.objectives import CALLoss, LagrangeMultiplier, SACLagLoss, TQCCostLoss
from coxq_torchrl.objectives.sac_lag import SACLagLoss as SACLagLossFromItsModule
from coxq_torchrl.trainers.builders import make_optimizers
from coxq_torchrl.transforms import CostRecentBudget

pytestmark = pytest.mark.filterwarnings("ignore:No target network updater")

LOSSES = {"tqc": TQCCostLoss, "sac_lag": SACLagLoss, "cal": CALLoss}
TERMS = ("loss_actor", "loss_qvalue", "loss_cost_qvalue", "loss_alpha", "loss_lagrangian")

# ---------------------------------------------------------------- forward is unchanged

# ``forward`` on one seed, computed before the losses were split into per-term methods.
PINNED_OPTIONS = {
    "tqc": (TQCCostLoss, dict(num_qvalue_nets=3, top_quantiles_to_drop_per_net=1)),
    "tqc_linear_mean": (
        TQCCostLoss,
        dict(multiplier="linear", lambda_init=0.5, penalty_coef=1.0, penalty_weight="batch_mean",
             cost_target_action="mean", cost_target_clamp=(0.0, 0.5)),
    ),
    "sac_lag": (SACLagLoss, {}),
    "cal": (CALLoss, dict(num_cost_qvalue_nets=3, lambda_init=0.6931)),
}
PINNED = {
    "tqc": {
        "loss_actor": -0.5424171686172485, "loss_qvalue": 0.5501940846443176,
        "loss_cost_qvalue": 0.5436767339706421, "loss_alpha": -2.228908061981201,
        "loss_lagrangian": 0.030372684821486473, "alpha": 0.5, "entropy": 1.2156345844268799,
        "lambda": 2.0, "q_reward": -0.004574489779770374, "q_cost_cvar": 0.004813658073544502,
        "penalty_weight": 1.8481366634368896, "grad_norm": 3.376006603240967,
    },
    "tqc_linear_mean": {
        "loss_actor": -0.5295915603637695, "loss_qvalue": 0.3443191647529602,
        "loss_cost_qvalue": 0.39490586519241333, "loss_alpha": -2.228908061981201,
        "loss_lagrangian": 0.051617156714200974, "alpha": 0.5, "entropy": 1.2156345844268799,
        "lambda": 0.5, "q_reward": -0.11367448419332504, "q_cost_cvar": -0.08323431015014648,
        "penalty_weight": 0.39676570892333984, "grad_norm": 3.3697617053985596,
    },
    "sac_lag": {
        "loss_actor": -0.0612768679857254, "loss_qvalue": 1.4436695575714111,
        "loss_cost_qvalue": 1.9998493194580078, "loss_alpha": -2.228908061981201,
        "loss_lagrangian": -0.07751348614692688, "alpha": 0.5, "entropy": 1.2156345844268799,
        "lambda": 2.0, "q_reward": -0.19275127351284027, "q_cost_cvar": 0.058756738901138306,
        "penalty_weight": 2.3875675201416016, "grad_norm": 5.030878067016602,
    },
    "cal": {
        "loss_actor": 0.5129362940788269, "loss_qvalue": 1.4436695575714111,
        "loss_cost_qvalue": 0.5773638486862183, "loss_alpha": -2.228908061981201,
        "loss_lagrangian": -0.16630928218364716, "alpha": 0.5, "entropy": 1.2156345844268799,
        "lambda": 0.6930999755859375, "q_reward": -0.19275127351284027,
        "q_cost_cvar": 0.2599498927593231, "penalty_weight": 3.0925989151000977,
        "grad_norm": 3.699291944503784,
    },
}


@pytest.mark.parametrize("case", sorted(PINNED))
def test_forward_is_pinned_to_the_values_before_the_per_term_split(case, make_coxq_loss,
                                                                    make_safe_batch):
    cls, options = PINNED_OPTIONS[case]
    loss = make_coxq_loss(cls, seed=1, q_cost_limit=0.02, alpha_init=0.5, **options)
    torch.manual_seed(2)
    out = loss(make_safe_batch(16, cost_rate=0.3, terminated=0.2))  # 30% costly, 20% terminal
    sum(out[k] for k in TERMS).backward()
    grads = [p.grad.norm() for p in loss.parameters() if p.grad is not None]
    got = {k: out[k].item() for k in out.keys()}
    got["grad_norm"] = torch.stack(grads).norm().item()
    assert set(got) == set(PINNED[case])
    for key, expected in PINNED[case].items():
        assert got[key] == pytest.approx(expected, rel=1e-6, abs=1e-7), key


# ---------------------------------------------------------------- the terms compose forward


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_each_term_equals_forwards_on_the_same_draws(name, make_coxq_loss, safe_batch):
    loss = make_coxq_loss(LOSSES[name], alpha_init=0.5)
    torch.manual_seed(7)
    out = loss(safe_batch)

    # forward's draws, term by term: a' (the targets) first, then ã (the actor).
    torch.manual_seed(7)
    target_r, target_c = loss.compute_target(safe_batch)
    loss_q, meta_q = loss.qvalue_loss(safe_batch, target=target_r)
    loss_c, meta_c = loss.cost_qvalue_loss(safe_batch, target=target_c)
    loss_actor, meta_actor = loss.actor_loss(safe_batch)  # computes its own cost value
    loss_lagrangian, meta_lambda = loss.lagrangian_loss(safe_batch)
    loss_alpha = loss.alpha_loss(meta_actor["log_prob"]).mean()
    for key, value in (
        ("loss_qvalue", loss_q),
        ("loss_cost_qvalue", loss_c),
        ("loss_actor", loss_actor),
        ("loss_lagrangian", loss_lagrangian),
        ("loss_alpha", loss_alpha),
        ("lambda", meta_lambda["lambda"]),
        ("q_cost_cvar", meta_c["cost_value"].mean()),
        ("q_reward", meta_q["q_value"].mean()),
        ("penalty_weight", meta_actor["penalty_weight"].mean()),
        ("entropy", -meta_actor["log_prob"].mean()),
    ):
        torch.testing.assert_close(value, out[key], rtol=0, atol=0, msg=key)

    # The critic terms draw their own target when none is given (a' first, as in forward).
    torch.manual_seed(7)
    torch.testing.assert_close(loss.qvalue_loss(safe_batch)[0], out["loss_qvalue"], rtol=0, atol=0)
    torch.manual_seed(7)
    torch.testing.assert_close(
        loss.cost_qvalue_loss(safe_batch)[0], out["loss_cost_qvalue"], rtol=0, atol=0
    )
    # TorchRL's name for the reward critic term gives the same term.
    torch.testing.assert_close(
        loss.qvalue_v2_loss(safe_batch, target=target_r)[0], out["loss_qvalue"], rtol=0, atol=0
    )


def test_actor_loss_carries_the_penalty_by_hand():
    # Constant critics: Q_r^mean = 1.875, Q_c^CVaR(s, ·) = 2.25 everywhere, α log π ≈ 0.
    # w = max(0, λ + c·(2.25 − d)) = 1 + 10·0.25 = 3.5, so L_π = −1.875 + 3.5·2.25 = 6.0.
    loss = make_loss(q_cost_limit=2.0, lambda_init=1.0, penalty_coef=10.0)
    set_small_case(loss)
    td = make_batch(reward=[0.0, 1.0], cost=[1.0, 0.0], terminated=[False, False])
    torch.manual_seed(0)
    loss_actor, metadata = loss.actor_loss(td)
    torch.testing.assert_close(loss_actor, torch.tensor(6.0), rtol=0, atol=1e-5)
    torch.testing.assert_close(metadata["penalty_weight"], torch.full((2,), 3.5))
    # TorchRL's reward-only TQC actor term on the same loss misses exactly w·Q_c = 7.875.
    torch.manual_seed(0)
    reward_only, _ = TQCLoss.actor_loss(loss, td)
    torch.testing.assert_close(loss_actor - reward_only, torch.tensor(7.875), rtol=0, atol=1e-5)
    # A given cost value at the buffer actions sets the weight: 1 + 10·(1 − 2) < 0 → w = 0.
    torch.manual_seed(0)
    unpenalised, metadata = loss.actor_loss(td, cost_value=torch.ones(2))
    assert metadata["penalty_weight"].eq(0).all()
    torch.testing.assert_close(unpenalised, torch.tensor(-1.875), rtol=0, atol=1e-5)


def test_lagrangian_loss_by_hand():
    # L_λ = exp(m)·(d − Q_c^CVaR(s, a)) = 0.5·(2 − 2.25) = −0.125: descent raises λ.
    loss = make_loss(q_cost_limit=2.0, lambda_init=0.5)
    set_small_case(loss)
    td = make_batch(reward=[0.0], cost=[0.0], terminated=[False])
    loss_lagrangian, metadata = loss.lagrangian_loss(td)
    torch.testing.assert_close(loss_lagrangian, torch.tensor(-0.125))
    torch.testing.assert_close(metadata["lambda"], torch.tensor(0.5))
    loss_lagrangian.backward()
    assert loss.lagrange.param.grad.item() == pytest.approx(-0.125)


def _trainable(loss):
    return {
        "actor": list(loss.actor_network_params.values(True, True)),
        "critic": list(loss.qvalue_network_params.values(True, True)),
        "cost_critic": list(loss.cost_qvalue_network_params.values(True, True)),
        "alpha": [loss.log_alpha],
        "lambda": [loss.lagrange.param],
    }


@pytest.mark.parametrize(
    ("term", "reached"),
    [
        ("actor_loss", {"actor"}),
        ("qvalue_loss", {"critic"}),
        ("cost_qvalue_loss", {"cost_critic"}),
        ("lagrangian_loss", {"lambda"}),
    ],
)
def test_a_term_called_alone_reaches_only_its_parameters(term, reached, coxq_loss, safe_batch):
    value, _ = getattr(coxq_loss, term)(safe_batch)
    value.backward()
    touched = {
        name
        for name, params in _trainable(coxq_loss).items()
        if any(p.grad is not None and p.grad.count_nonzero() > 0 for p in params)
    }
    assert touched == reached


def test_terms_leave_the_input_tensordict_alone(coxq_loss, safe_batch):
    before = safe_batch.clone()
    coxq_loss.compute_target(safe_batch)
    for term in ("qvalue_loss", "cost_qvalue_loss", "actor_loss", "lagrangian_loss"):
        getattr(coxq_loss, term)(safe_batch)
    assert set(safe_batch.keys(True, True)) == set(before.keys(True, True))
    assert (safe_batch == before).all()


# ---------------------------------------------------------------- td_error


def test_td_error_by_hand_and_written_only_on_request():
    # Reward: online means (1.75, 2); y_r means r + γ(1 − term)·1.5 = (1.75, −0.5, 2.75):
    #   max_n |ȳ − Z̄_n| = (0.25, 2.5, 1.0).
    # Cost: online means (2.5, 1.25); y_c means (1.25, 1, 1.75): (1.25, 1.5, 0.75).
    td = make_batch(
        reward=[1.0, -0.5, 2.0], cost=[0.0, 1.0, 0.5], terminated=[False, True, False],
        done=[False, True, True],
    )
    quiet = make_loss()
    set_small_case(quiet)
    quiet(td)
    assert "td_error" not in td.keys()

    loss = make_loss(write_priority=True)
    set_small_case(loss)
    target_r, target_c = loss.compute_target(td)
    _, meta_r = loss.qvalue_loss(td, target=target_r)
    _, meta_c = loss.cost_qvalue_loss(td, target=target_c)
    torch.testing.assert_close(meta_r["td_error"], torch.tensor([0.25, 2.5, 1.0]))
    torch.testing.assert_close(meta_c["td_error"], torch.tensor([1.25, 1.5, 0.75]))
    loss(td)
    torch.testing.assert_close(td["td_error"], torch.tensor([1.5, 4.0, 1.75]))
    assert not td["td_error"].requires_grad

    loss.set_keys(priority="my_priority")
    out = loss(td)
    torch.testing.assert_close(td["my_priority"], torch.tensor([1.5, 4.0, 1.75]))
    assert "my_priority" not in out.keys()


def _segment_tree_error():
    """Why TorchRL's prioritized sampler cannot be built here, or ``None`` when it can."""
    try:
        from torchrl._torchrl import SumSegmentTreeFp32  # noqa: F401
    except ImportError as err:  # the C++ extension, built against another torch
        return str(err)
    return None


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_td_error_has_the_key_shape_and_values_the_prioritized_buffer_reads(
    name, make_coxq_loss, make_safe_batch
):
    # TensorDictPrioritizedReplayBuffer.update_tensordict_priority(sample) reads
    # sample[priority_key] (default "td_error"), reshapes it to (B, -1) and reduces dim 1 with
    # the sampler's reduction, then strips trailing dims of sample["index"] until its shape is
    # the priority's: a (B,) priority next to the buffer's (B,) index reaches
    # update_priority(index, priority) unchanged. A uniform TorchRL buffer samples the batch
    # (it needs no C++ extension), so this runs wherever the end-to-end test below is skipped.
    signature = inspect.signature(TensorDictPrioritizedReplayBuffer.__init__)
    key = signature.parameters["priority_key"].default
    loss = make_coxq_loss(LOSSES[name], write_priority=True)
    assert loss.tensor_keys.priority == key == "td_error"
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(16), batch_size=8)
    rb.extend(make_safe_batch(16))
    sample = rb.sample()
    torch.manual_seed(3)
    loss(sample)
    torch.manual_seed(3)  # the same next-action draw, term by term
    target_r, target_c = loss.compute_target(sample)
    _, meta_r = loss.qvalue_loss(sample, target=target_r)
    _, meta_c = loss.cost_qvalue_loss(sample, target=target_c)
    priority, index = sample.get(key), sample.get("index")
    assert priority.shape == index.shape == (8,)
    assert priority.dtype == torch.float32 and not priority.requires_grad
    assert (priority > 0).all()
    assert torch.equal(priority, meta_r["td_error"] + meta_c["td_error"])


@pytest.mark.skipif(
    _segment_tree_error() is not None,
    reason=f"torchrl's C++ extension (the prioritized sampler's segment tree) does not load "
    f"against this torch build: {_segment_tree_error()}",
)
def test_prioritized_replay_buffer_takes_the_losss_td_error(make_coxq_loss, make_safe_batch):
    rb = TensorDictPrioritizedReplayBuffer(
        alpha=1.0, beta=1.0, eps=1e-8, storage=LazyTensorStorage(16), batch_size=8
    )
    rb.extend(make_safe_batch(16))
    loss = make_coxq_loss(write_priority=True)
    sample = rb.sample()
    before = rb.sampler.state_dict()["_sum_tree"][torch.arange(16)].clone()
    assert torch.equal(before, torch.ones(16))  # every transition at the default priority
    loss(sample)
    assert sample["td_error"].shape == (8,)
    rb.update_tensordict_priority(sample)
    after = rb.sampler.state_dict()["_sum_tree"][torch.arange(16)]
    index, td_error = sample["index"], sample["td_error"]
    last = {i.item(): e.item() for i, e in zip(index, td_error, strict=True)}  # repeats: last
    for i, e in last.items():
        assert after[i].item() == pytest.approx(e, rel=1e-4, abs=1e-6)  # (e + eps)^alpha
    untouched = [i for i in range(16) if i not in last]
    assert torch.equal(after[untouched], before[untouched])


# ---------------------------------------------------------------- importance weights


def _per_sample_terms(loss, batch, seed):
    """Every ``loss_*`` term per sample (``reduction="none"``) on ``batch`` and ``seed``."""
    reduction, loss.reduction = loss.reduction, "none"
    try:
        torch.manual_seed(seed)
        out = loss(batch)
    finally:
        loss.reduction = reduction
    return {k: out[k] for k in TERMS}


@pytest.mark.parametrize("name", sorted(LOSSES))
@pytest.mark.parametrize("reduction", ["mean", "sum"])
def test_priority_weights_weight_every_term_as_torchrl_does(
    name, reduction, make_coxq_loss, make_safe_batch
):
    # A prioritized buffer's sample carries "priority_weight": every term is then the
    # weighted mean Σ w l / Σ w (sum: Σ w l) of its per-sample values, as SACLoss reduces.
    loss = make_coxq_loss(LOSSES[name], reduction=reduction)
    batch = make_safe_batch(16, seed=4)
    assert loss.tensor_keys.priority_weight == "priority_weight"
    per_sample = _per_sample_terms(loss, batch, seed=3)
    weights = torch.linspace(0.1, 2.0, 16)
    weighted = batch.clone().set("priority_weight", weights)
    torch.manual_seed(3)
    out = loss(weighted)
    for term in TERMS:
        expected = (per_sample[term] * weights).sum()
        if reduction == "mean":
            expected = expected / weights.sum()
        torch.testing.assert_close(out[term], expected, rtol=1e-5, atol=1e-6, msg=term)
    # The weights move the critic terms (they differ per sample).
    torch.manual_seed(3)
    plain = loss(batch)
    assert not torch.allclose(out["loss_qvalue"], plain["loss_qvalue"])
    assert not torch.allclose(out["loss_cost_qvalue"], plain["loss_cost_qvalue"])
    # Opting out ignores the entry: the unweighted losses to the bit.
    loss.use_prioritized_weights = False
    torch.manual_seed(3)
    ignored = loss(weighted)
    for term in TERMS:
        assert torch.equal(ignored[term], plain[term]), term


def test_without_priority_weights_every_term_is_the_plain_mean(make_coxq_loss, make_safe_batch):
    # No weight entry (uniform replay): the reduction is Tensor.mean of the per-sample values,
    # bit for bit, so training without prioritized replay is unchanged.
    loss = make_coxq_loss()
    batch = make_safe_batch(16, seed=4)
    per_sample = _per_sample_terms(loss, batch, seed=3)
    torch.manual_seed(3)
    out = loss(batch)
    for term in TERMS:
        assert torch.equal(out[term], per_sample[term].mean()), term
    # The per-term methods weight too (here the reward critics' loss on its own).
    weights = torch.rand(16) + 0.5
    torch.manual_seed(3)
    target_r, _ = loss.compute_target(batch)
    term, _ = loss.qvalue_loss(batch.clone().set("priority_weight", weights), target=target_r)
    torch.testing.assert_close(term, (per_sample["loss_qvalue"] * weights).sum() / weights.sum())


@pytest.mark.parametrize("cost_priority", [1.0, 4.0])
def test_the_trainers_replay_carries_no_priority_weights(
    cost_priority, make_coxq_loss, make_safe_batch
):
    # The trainer samples from make_replay_buffer: uniform (RandomSampler) or the
    # cost-prioritised sampler, which by design has no importance correction. Neither writes
    # "priority_weight", so training reduces every term as the plain mean.
    from coxq_torchrl.collectors import make_replay_buffer

    loss = make_coxq_loss()
    replay = make_replay_buffer(32, 8, keys=loss.in_keys, cost_priority=cost_priority)
    replay.extend(make_safe_batch(32, seed=1))
    sample = replay.sample()
    assert loss.tensor_keys.priority_weight not in sample.keys(True)
    per_sample = _per_sample_terms(loss, sample, seed=2)
    torch.manual_seed(2)
    out = loss(sample)
    assert all(torch.equal(out[t], per_sample[t].mean()) for t in TERMS)


# ---------------------------------------------------------------- optimiser groups


def test_param_groups_cover_every_trainable_parameter_once(make_coxq_loss):
    loss = make_coxq_loss()
    groups = loss.param_groups(lr_actor=1.0, lr_critic=2.0, lr_alpha=3.0, lr_lambda=4.0)
    assert [(g["name"], g["lr"]) for g in groups] == [
        ("actor", 1.0), ("critic", 2.0), ("lambda", 4.0), ("alpha", 3.0)
    ]
    grouped = [id(p) for g in groups for p in g["params"]]
    assert len(grouped) == len(set(grouped))
    trainable = {id(p) for p in loss.parameters() if p.requires_grad}
    assert set(grouped) == trainable
    parts = _trainable(loss)
    assert {id(p) for p in groups[1]["params"]} == {
        id(p) for p in parts["critic"] + parts["cost_critic"]
    }
    # fixed α is a buffer: no group for it
    fixed = make_coxq_loss(fixed_alpha=True)
    names = [g["name"] for g in fixed.param_groups(
        lr_actor=1.0, lr_critic=1.0, lr_alpha=1.0, lr_lambda=1.0)]
    assert names == ["actor", "critic", "lambda"]


@pytest.mark.parametrize("name", ["lr_actor", "lr_critic", "lr_alpha", "lr_lambda"])
@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), True])
def test_param_groups_reject_bad_learning_rates(name, bad, coxq_loss):
    lrs = {**dict(lr_actor=1e-3, lr_critic=1e-3, lr_alpha=1e-3, lr_lambda=1e-3), name: bad}
    with pytest.raises(ValueError, match=rf"{name} must be a finite number > 0, got {bad!r}"):
        coxq_loss.param_groups(**lrs)


def test_make_optimizers_builds_one_adam_per_group(coxq_loss):
    optim = dict(lr_actor=1e-4, lr_critic=2e-4, lr_alpha=3e-4, lr_lambda=4e-4)
    optimizers = make_optimizers({"optim": optim}, coxq_loss)
    groups = coxq_loss.param_groups(**optim)
    assert list(optimizers) == [g["name"] for g in groups]
    for g in groups:
        (adam_group,) = optimizers[g["name"]].param_groups
        assert adam_group["lr"] == g["lr"]
        assert [id(p) for p in adam_group["params"]] == [id(p) for p in g["params"]]


# ---------------------------------------------------------------- the multiplier


def test_multiplier_forms_projection_and_loss():
    log = LagrangeMultiplier(2.0, log_lambda_min=-1.0)
    assert log.value.item() == pytest.approx(2.0)
    with torch.no_grad():
        log.param.fill_(-3.0)
    log.project_()
    assert log.param.item() == -1.0  # m >= log_lambda_min
    linear = LagrangeMultiplier(0.5, parametrisation="linear", lambda_max=2.0)
    with torch.no_grad():
        linear.param.fill_(-1.0)
    assert linear.value.item() == 0.0 and linear.param.item() == 0.0  # projected when read
    # L = λ·(d − Q_c); the gradient is the slack even at the clamp
    loss = linear.loss(torch.tensor([3.0, 1.0]), torch.tensor(1.0)).mean()
    loss.backward()
    assert linear.param.grad.item() == pytest.approx(-1.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(lambda_init=1.0, parametrisation="exp"), "parametrisation must be 'log' or"),
        (dict(lambda_init=0.0), "lambda_init must be > 0"),
        (dict(lambda_init=3.0, parametrisation="linear", lambda_max=2.0), "lambda_init must be in"),
        (dict(lambda_init=1.0, lambda_max=0.0), "lambda_max must be a finite number > 0"),
        (dict(lambda_init=1.0, log_lambda_min=float("inf")), "log_lambda_min must be None or"),
        (dict(lambda_init=0.1, log_lambda_min=0.0), r"below exp\(log_lambda_min=0.0\)"),
    ],
)
def test_multiplier_errors_name_the_parameter(kwargs, message):
    with pytest.raises(ValueError, match=message):
        LagrangeMultiplier(**kwargs)


@pytest.mark.parametrize("name", sorted(LOSSES))
def test_every_lagrangian_loss_holds_the_multiplier_module(name, make_coxq_loss):
    loss = make_coxq_loss(LOSSES[name])
    assert isinstance(loss.lagrange, LagrangeMultiplier)
    assert loss.multiplier.item() == pytest.approx(loss.lagrange.value.item())
    assert {"lagrange.param", "lagrange.lambda_max"} <= set(loss.state_dict())


def test_the_multiplier_state_loads_only_under_its_module(make_coxq_loss):
    # λ lives in ``lagrange`` (a LagrangeMultiplier); the loss's root holds no multiplier key.
    source = make_coxq_loss(lambda_init=3.0)
    fresh = make_coxq_loss(lambda_init=1.0, seed=5)
    fresh.load_state_dict(source.state_dict())
    assert fresh.multiplier.item() == pytest.approx(3.0)
    flat = {
        {"lagrange.param": "lagrange_param", "lagrange.lambda_max": "lambda_max"}.get(k, k): v
        for k, v in source.state_dict().items()
    }
    with pytest.raises(RuntimeError, match=r"Missing key\(s\).*lagrange\.param"):
        make_coxq_loss(seed=5).load_state_dict(flat)


# ---------------------------------------------------------------- SAC-Lag by constructor


def test_sac_lag_is_tqc_cost_configured_by_its_constructor(make_coxq_loss, safe_batch):
    assert SACLagLoss is SACLagLossFromItsModule
    sac_lag = make_coxq_loss(SACLagLoss, alpha_init=0.5)
    configured = make_coxq_loss(
        TQCCostLoss, alpha_init=0.5, num_qvalue_nets=2, num_quantiles=1,
        top_quantiles_to_drop_per_net=0, bottom_cost_quantiles_to_drop_per_net=0,
        reward_atoms_to_drop=1, cost_atoms_to_drop=1, cvar_fraction=1.0,
        critic_loss_type="mse", actor_reward_reduction="min",
    )
    torch.manual_seed(0)
    a = sac_lag(safe_batch)
    torch.manual_seed(0)
    b = configured(safe_batch)
    for key in sac_lag.out_keys:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(reward_atoms_to_drop=1), "top_quantiles_to_drop_per_net .* or reward_atoms_to_drop"),
        (dict(cost_atoms_to_drop=-1), "cost_atoms_to_drop must be an integer >= 0"),
        (dict(top_quantiles_to_drop_per_net=0, reward_atoms_to_drop=8), "reward_atoms_to_drop = 8"),
        (dict(critic_loss_type="l1"), "critic_loss_type must be 'quantile_huber' or 'mse'"),
        (dict(actor_reward_reduction="max"), "actor_reward_reduction must be 'mean' or 'min'"),
        (dict(write_priority=1), "write_priority must be a bool"),
    ],
)
def test_new_constructor_arguments_are_checked(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_loss(**kwargs)


@pytest.mark.parametrize("cls", [SACLagLoss, CALLoss])
@pytest.mark.parametrize("name", ["critic_loss_type", "actor_reward_reduction"])
def test_variants_refuse_the_arguments_they_fix(cls, name, make_coxq_loss):
    with pytest.raises(ValueError, match=f"fixes .*{name}"):
        make_coxq_loss(cls, **{name: "mean"})


# ---------------------------------------------------------------- the budget from the loss


def test_cost_budget_from_loss_reads_the_limit_once(actor, critics):
    loss = TQCCostLoss(actor, *critics, q_cost_limit=2.75, num_qvalue_nets=2, num_quantiles=4,
                       top_quantiles_to_drop_per_net=1, bottom_cost_quantiles_to_drop_per_net=1)
    budget = CostRecentBudget.from_loss(loss, gamma=GAMMA, window=4)
    assert (budget.q_cost_limit, budget.target, budget.gamma) == (2.75, 2.75, GAMMA)
    with pytest.raises(ValueError, match="reads q_cost_limit from the loss"):
        CostRecentBudget.from_loss(loss, gamma=GAMMA, q_cost_limit=1.0)
    with pytest.raises(ValueError, match="loss must have a q_cost_limit .* got TQCLoss"):
        CostRecentBudget.from_loss(TQCLoss.__new__(TQCLoss), gamma=GAMMA)
