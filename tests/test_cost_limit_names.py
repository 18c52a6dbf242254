"""The two cost limits have two names: ``episode_cost_limit`` (D, per episode, undiscounted) and
``q_cost_limit`` (d = (D / T) / (1 − γ), on the Q scale). A component given the old
``cost_limit=`` refuses it with the conversion; a task's D, T and γ (and its d) come from the
task registry, and the configs read them from there."""

import dataclasses
import importlib
import inspect
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SMALL_LOSS, actor_of, critics_of
from omegaconf import OmegaConf
from toy_run import CONFIGS, compose_config

from coxq_torchrl.envs import TaskInfo, get_task
from coxq_torchrl.envs import registry as env_registry
from coxq_torchrl.envs.registry import register_family
from coxq_torchrl.modules import COXExplorationModule
from coxq_torchrl.objectives import CALLoss, PIDLagrangian, SACLagLoss, TQCCostLoss
from coxq_torchrl.trainers import ConfigError, builders, validate_config
from coxq_torchrl.transforms import CostRecentBudget

REPO = Path(__file__).resolve().parents[1]
Q_MESSAGE = (
    r"{} takes q_cost_limit \(d, the limit on the Q scale\), not cost_limit \(got "
    r"cost_limit=2\.0\); for an episodic limit D over horizon T with discount γ use "
    r"q_cost_limit=episodic_to_q_limit\(D, horizon=T, gamma=γ\) or get_task\(name\)\.q_cost_limit"
)
D_MESSAGE = (
    r"{} takes episode_cost_limit \(D, the limit on an episode's undiscounted cost sum\), not "
    r"cost_limit \(got cost_limit=2\.0\); a limit d on the Q scale over horizon T with discount "
    r"γ is D = d · \(1 − γ\) · T"
)


# ------------------------------------------------------------- the old keyword is refused
@pytest.mark.parametrize("cls", [TQCCostLoss, SACLagLoss, CALLoss])
def test_a_loss_given_cost_limit_says_it_takes_q_cost_limit_and_how_to_convert(cls):
    options = {"lambda_init": 2.0}
    if cls is TQCCostLoss:
        options.update(num_qvalue_nets=2, num_quantiles=4, top_quantiles_to_drop_per_net=1,
                       bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5)
    m = options.get("num_quantiles", 1)
    with pytest.raises(ValueError, match=Q_MESSAGE.format(cls.__name__)) as err:
        cls(actor_of(), *critics_of(m), cost_limit=2.0, **options)
    assert isinstance(err.value, TypeError)  # as Python's own unexpected keyword would be
    # Also when both names are given: the old one is never ignored.
    with pytest.raises(ValueError, match=cls.__name__ + " takes q_cost_limit"):
        cls(actor_of(), *critics_of(m), cost_limit=2.0, q_cost_limit=0.8, **options)


def test_the_budget_given_cost_limit_says_it_takes_q_cost_limit():
    with pytest.raises(ValueError, match=Q_MESSAGE.format("CostRecentBudget")):
        CostRecentBudget(cost_limit=2.0, gamma=0.95)


def test_pid_lagrangian_and_the_registry_given_cost_limit_say_they_take_episode_cost_limit():
    with pytest.raises(ValueError, match=D_MESSAGE.format("PIDLagrangian")):
        PIDLagrangian(cost_limit=2.0)
    toy = get_task("ToyHazard-v0")
    with pytest.raises(ValueError, match=D_MESSAGE.format("TaskInfo")):
        TaskInfo(name="Renamed-v0", family="test", build=toy.build, cost_limit=2.0, horizon=50)
    with pytest.raises(ValueError, match=D_MESSAGE.format("register_family")):
        register_family("test", ["Renamed-v0"], toy.build, cost_limit=2.0, horizon=50)
    assert "Renamed-v0" not in env_registry.available_envs()


def test_the_new_names_take_the_limits():
    loss = TQCCostLoss(actor_of(), *critics_of(), **SMALL_LOSS)
    assert loss.q_cost_limit.item() == pytest.approx(0.1)
    assert CostRecentBudget.from_loss(loss, gamma=0.95).q_cost_limit == pytest.approx(0.1)
    assert CostRecentBudget(q_cost_limit=0.8, gamma=0.95).target == 0.8
    pid = PIDLagrangian(episode_cost_limit=2.0, ki=1.0, kp=0.0, kd=0.0, lambda_init=0.0)
    assert pid.update(5.0) == pytest.approx(3.0)  # I = K_i (J_c − D) = 5 − 2


PACKAGES = ("objectives", "modules", "transforms", "envs", "envs.registry", "collectors",
            "functional")


def _public_callables():
    """(where, callable) of every name the user-facing packages export."""
    for package in PACKAGES:
        module = importlib.import_module(f"coxq_torchrl.{package}")
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isclass(obj):
                yield f"{package}.{name}", obj.__init__
                for attr, member in vars(obj).items():
                    if not attr.startswith("_") and inspect.isfunction(member):
                        yield f"{package}.{name}.{attr}", member
                    if isinstance(member, classmethod | staticmethod):
                        yield f"{package}.{name}.{attr}", member.__func__
            elif callable(obj):
                yield f"{package}.{name}", obj


def test_no_public_signature_or_attribute_keeps_the_ambiguous_name():
    seen, offenders = set(), []
    for where, fn in _public_callables():
        try:
            params = inspect.signature(fn).parameters
        except (TypeError, ValueError):  # a C slot wrapper (object.__init__): no names
            continue
        seen.add(where)
        offenders += [where for p in params if p == "cost_limit"]
    for package in PACKAGES:
        module = importlib.import_module(f"coxq_torchrl.{package}")
        offenders += [f"{package}.{n}.cost_limit" for n in module.__all__
                      if inspect.isclass(getattr(module, n))
                      and hasattr(getattr(module, n), "cost_limit")]
    assert offenders == []
    # The check did read the signatures that carried the name before.
    assert {"objectives.TQCCostLoss", "objectives.SACLagLoss", "objectives.CALLoss",
            "objectives.PIDLagrangian", "transforms.CostRecentBudget", "envs.TaskInfo",
            "envs.registry.register_family", "functional.episodic_to_q_limit",
            "objectives.LagrangeMultiplier.loss"} <= seen
    assert "episode_cost_limit" in inspect.signature(TaskInfo).parameters
    assert "q_cost_limit" in inspect.signature(TQCCostLoss.__init__).parameters


def test_exploration_names_the_old_attribute_of_a_hand_written_critic_source():
    class OldCritics:  # the ExplorationCritics interface, with d under its old name
        cvar_fraction, penalty_coef, num_quantiles, num_qvalue_nets = 0.5, 10.0, 4, 2
        multiplier, cost_limit = torch.tensor(1.0), torch.tensor(0.5)

        def critic_quantiles(self, tensordict, action=None, *, signal):
            return action.new_zeros((2, *action.shape[:-1], 4))

    with pytest.raises(TypeError, match="it has cost_limit, the old name: the interface reads "
                                        r"q_cost_limit \(d, the limit on the Q scale\)"):
        COXExplorationModule(actor_of(), OldCritics(), mode="cox")


# ------------------------------------------------------------- the registry is the source
def test_task_info_has_gamma_and_the_q_scale_limit_by_hand():
    toy = get_task("ToyHazard-v0")
    assert (toy.episode_cost_limit, toy.horizon, toy.gamma) == (2.0, 50, 0.95)
    assert toy.q_cost_limit == pytest.approx(0.8, rel=1e-12)  # (2 / 50) / (1 − 0.95)
    velocity = get_task("SafetyHopperVelocity-v1")
    assert (velocity.episode_cost_limit, velocity.horizon, velocity.gamma) == (25.0, 1000, 0.99)
    assert velocity.q_cost_limit == pytest.approx(2.5, rel=1e-12)  # (25 / 1000) / 0.01
    speed = get_task("SpeedLimit1D-v0")
    assert speed.q_cost_limit == pytest.approx(2.5, rel=1e-12)  # (5 / 200) / 0.01
    with pytest.raises(ValueError, match=r"task 'Bad-v0': gamma must be in \[0, 1\), got 1\.0"):
        dataclasses.replace(toy, name="Bad-v0", gamma=1.0)


def test_env_configs_leave_gamma_to_the_registry():
    for path in sorted((CONFIGS / "env").glob("*.yaml")):
        env = OmegaConf.load(path)
        assert env.get("gamma") is None, f"{path.name} sets gamma: the registry's is the one"
        assert "cost_limit" not in env, path.name


@pytest.mark.parametrize("name", ["ToyHazard-v0", "SafetyHopperVelocity-v1",
                                  "SafetyPointGoal1-v0", "SpeedLimit2D-v0"])
def test_a_validated_config_takes_gamma_and_d_from_the_registry(name):
    full = validate_config(compose_config(f"env={name}"))
    task = get_task(name)
    assert (full["env"]["gamma"], full["env"]["episode_cost_limit"]) == (
        task.gamma, task.episode_cost_limit)
    assert builders.q_cost_limit(full) == pytest.approx(task.q_cost_limit, rel=1e-12)


def test_the_config_reads_gamma_from_the_registry_not_from_a_yaml(monkeypatch):
    toy = get_task("ToyHazard-v0")
    monkeypatch.setitem(env_registry._TASKS, "ToyHazard-v0", dataclasses.replace(toy, gamma=0.9))
    full = validate_config(compose_config("env=ToyHazard-v0"))
    assert full["env"]["gamma"] == 0.9
    assert builders.q_cost_limit(full) == pytest.approx((2.0 / 50) / 0.1)  # 0.4


def test_an_override_of_a_task_constant_still_wins():
    full = validate_config(compose_config("env=ToyHazard-v0", "env.gamma=0.9",
                                          "env.episode_cost_limit=4.0"))
    assert (full["env"]["gamma"], full["env"]["episode_cost_limit"]) == (0.9, 4.0)
    assert builders.q_cost_limit(full) == pytest.approx((4.0 / 50) / 0.1)  # 0.8
    # The navigation preset's d is its own value, not (D / T) / (1 − γ) = (10/1000)/0.025 = 0.4.
    nav = validate_config(compose_config("env=SafetyPointGoal1-v0", "preset=navigation"))
    assert nav["env"]["gamma"] == 0.975 and nav["algo"]["q_cost_limit"] == 1.0
    assert builders.q_cost_limit(nav) == 1.0


# ------------------------------------------------------------- old config keys are refused
@pytest.mark.parametrize("key, new", [
    ("env.cost_limit", "it is now env.episode_cost_limit"),
    ("algo.cost_limit_q", "it is now algo.q_cost_limit"),
    ("algo.cost_limit", "set env.episode_cost_limit or algo.q_cost_limit instead"),
])
def test_an_old_key_in_a_config_is_refused_with_its_new_name(key, new):
    plain = validate_config(compose_config("env=ToyHazard-v0"))
    section, name = key.split(".")
    old = {**plain, section: {**plain[section], name: 2.0}}
    with pytest.raises(ConfigError, match=rf"config key '{key}' is no longer a key: {new} "
                                          r"\(env.episode_cost_limit is D, .* algo.q_cost_limit "
                                          r"is d, the limit on the Q scale"):
        validate_config(old)


@pytest.mark.parametrize("override", [
    "env.cost_limit=2", "+env.cost_limit=2", "++algo.cost_limit_q=0.8", "~env.cost_limit",
    "algo.cost_limit=0.8,1.0",
])
def test_an_old_key_on_the_command_line_is_refused_before_hydra(override):
    from coxq_torchrl.configs.schema import check_override_names

    key = override.lstrip("~+").partition("=")[0]
    with pytest.raises(ConfigError, match=rf"^override {re.escape(repr(override))}: config key "
                                          rf"'{key}' is no longer a key: "):
        check_override_names(["env=ToyHazard-v0", override])


def test_the_script_refuses_env_cost_limit_with_its_new_name(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(REPO / "train_coxq.py"), "env=ToyHazard-v0", "env.cost_limit=2"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env=dict(os.environ, PYTHONPATH=str(REPO)),
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert ("invalid config: override 'env.cost_limit=2': config key 'env.cost_limit' is no "
            "longer a key: it is now env.episode_cost_limit (env.episode_cost_limit is D") \
        in proc.stderr
    assert "Traceback" not in proc.stderr and list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------- old run configs
def test_the_analysis_reads_old_and_new_run_configs_and_fills_gamma_from_the_registry():
    from coxq_torchrl.analysis.run_measures import CUMULATIVE_COST, interval_cost_q
    from coxq_torchrl.analysis.runs import Run

    assert Run(Path("old"), {"env": {"cost_limit": 3.0}}).episode_cost_limit == 3.0
    assert Run(Path("new"), {"env": {"episode_cost_limit": 4.0}}).episode_cost_limit == 4.0
    steps = np.array([100.0, 200.0])
    run = Run(Path("r"), {"env": {"name": "ToyHazard-v0", "episode_cost_limit": None,
                                  "gamma": None}},
              {CUMULATIVE_COST: (steps, np.array([5.0, 15.0]))})
    assert (run.episode_cost_limit, run.gamma) == (2.0, 0.95)
    # cost per step / (1 − γ): 5 / 100 / 0.05 = 1 and 10 / 100 / 0.05 = 2
    np.testing.assert_allclose(interval_cost_q(run)[1], [1.0, 2.0])
    assert math.isclose(run.gamma, get_task("ToyHazard-v0").gamma)


def test_the_readme_agent_reads_the_task_constants_from_the_registry():
    block = re.findall(r"```python\n(.*?)```", (REPO / "README.md").read_text(), re.S)[0]
    assert "gamma, d = task.gamma, task.q_cost_limit" in block
    assert "OmegaConf" not in block and "configs/env" not in block
    assert "q_cost_limit=d" in block and re.search(r"(?<!q_)cost_limit=", block) is None
