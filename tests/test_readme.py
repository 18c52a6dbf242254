"""The README's agent runs as written, end to end, in every exploration mode (docs must not
drift from the code)."""

import math
import re
from pathlib import Path

import pytest
import torch

from coxq_torchrl.envs import get_task
from coxq_torchrl.modules import EpisodeBudgetShield
from coxq_torchrl.transforms import CostRecentBudget

README = Path(__file__).resolve().parents[1] / "README.md"
MODE_LINE = 'TASK, MODE = "ToyHazard-v0", "cox"'
FRAMES_LINE = "FRAMES, WARMUP = 4000, 1000"


def _agent_block() -> str:
    block = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)[0]
    assert MODE_LINE in block and FRAMES_LINE in block, "the README example changed shape"
    return block


def _run(mode: str, frames: int = 240, warmup: int = 160) -> dict:
    block = _agent_block().replace(MODE_LINE, f'TASK, MODE = "ToyHazard-v0", "{mode}"')
    block = block.replace(FRAMES_LINE, f"FRAMES, WARMUP = {frames}, {warmup}")
    scope: dict = {"__name__": "readme"}
    exec(compile(block, str(README), "exec"), scope)  # noqa: S102
    return scope


@pytest.mark.parametrize("mode", ["cox", "optimistic", "none"])
def test_readme_agent_trains_and_evaluates(mode, capsys):
    scope = _run(mode)
    task = get_task("ToyHazard-v0")
    # Task constants from the registry and the shipped config: d = (2 / 50) / (1 - 0.95).
    assert scope["d"] == pytest.approx(task.episode_cost_limit / task.horizon / (1 - 0.95))
    assert scope["frames"] == 240
    replay, loss = scope["replay"], scope["loss"]
    assert len(replay) == 240
    stored = set(replay.storage[:].keys(True, True)) - {"index"}
    assert stored == set(loss.in_keys)
    # 80 updates after the warm-up: the multiplier and the critics moved.
    assert loss.multiplier.item() != pytest.approx(1.0)
    evaluation = scope["evaluation"]
    assert set(evaluation) == {"eval/return", "eval/cost", "eval/episode_length"}
    assert all(math.isfinite(v) for v in evaluation.values())
    assert 1 <= evaluation["eval/episode_length"] <= task.horizon
    assert "D = 2.0" in capsys.readouterr().out
    budget, env, policy = scope["budget"], scope["env"], scope["policy"]
    budgets = [t for t in env.transform if isinstance(t, CostRecentBudget)]
    if mode == "cox":
        # δ adapted on the env, from e, only after the warm-up: one Adam step per transition.
        assert budgets == [budget] and budget._adam_t.item() == 240 - 160
        assert budget.delta != pytest.approx(math.e)
    else:
        # The library's orac and tqc_lag configs: no budget, δ fixed at e.
        assert budget is None and budgets == [] and policy.delta == math.e


def test_readme_batches_carry_the_exploration_diagnostics():
    scope = _run("cox", frames=128, warmup=128)
    collector = scope["make_collector"](
        scope["env"], scope["policy"], frames_per_batch=4, total_frames=4
    )
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    for name in ("eta", "cap_violated", "mgda_active", "shift_norm"):
        assert batch["cox", name].shape == batch["next", "reward"].shape
    assert (batch["cox", "shift_norm"] <= batch["cox_delta"] * (1 + 1e-5)).all()


def test_readme_foreign_env_recipe_gives_the_safe_env_contract():
    text = README.read_text()
    at = text.index("MySafeEnv-v0")
    block = text[text.rindex("```\n", 0, at) + 4 : text.index("```", at)]
    block = "import coxq_torchrl.envs\n" + block.replace("MySafeEnv-v0",
                                                         "coxq/SafetySwimmerVelocity-v1")
    scope: dict = {}
    exec(compile(block, str(README), "exec"), scope)  # noqa: S102
    td = scope["env"].rollout(3)
    assert td["next", "cost"].dtype == td["next", "observation"].dtype == torch.float32
    assert td["next", "cost"].shape == td["next", "reward"].shape
    assert {"step_count", "episode_reward", "episode_cost"} <= set(td["next"].keys())


def _floor_block() -> str:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    return next(b for b in blocks if "CollectionCostFloor" in b)


def test_readme_cost_floor_lines_run_in_the_agent(capsys):
    """The README's CollectionCostFloor lines, spliced into its agent where they say."""
    marker = "# in the collection loop, right after replay.extend(batch):\n"
    setup, loop = _floor_block().split(marker)
    block = _agent_block().replace(MODE_LINE, 'TASK, MODE = "ToyHazard-v0", "cox"')
    block = block.replace(FRAMES_LINE, "FRAMES, WARMUP = 240, 160")
    assert "frames = 0\n" in block and "    replay.extend(batch)\n" in block
    block = block.replace("frames = 0\n", setup + "frames = 0\n", 1)
    indented = "".join(f"    {line}\n" for line in loop.splitlines() if line.strip())
    block = block.replace("    replay.extend(batch)\n", "    replay.extend(batch)\n" + indented, 1)
    scope: dict = {"__name__": "readme"}
    exec(compile(block, str(README), "exec"), scope)  # noqa: S102
    floor, loss = scope["floor"], scope["loss"]
    assert int(floor.seen) == 240  # every collected transition went through the floor
    assert loss.lagrange.floor.item() == pytest.approx(floor.value)
    assert math.isfinite(floor.recent_episode_cost)


def _run_with_lines_after_the_policy(marker: str, old: str, new: str, prefix: str = "") -> dict:
    """The README agent on the toy CMDP (240 frames) with the README block that holds
    ``marker`` spliced in right after its policy line, ``old`` replaced by ``new`` in it."""
    lines = next(b for b in re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
                 if marker in b)
    spliced = lines.replace(old, new)
    assert spliced != lines, f"the README lines with {marker} changed shape"
    policy_line = "policy = COXExplorationModule(actor, loss, mode=MODE, delta=math.e)"
    block = _agent_block().replace(MODE_LINE, 'TASK, MODE = "ToyHazard-v0", "cox"')
    block = block.replace(FRAMES_LINE, "FRAMES, WARMUP = 240, 160")
    line = next(ln for ln in block.splitlines() if ln.startswith(policy_line))
    block = block.replace(line + "\n", line + "\n" + prefix + spliced, 1)
    scope: dict = {"__name__": "readme"}
    exec(compile(block, str(README), "exec"), scope)  # noqa: S102
    return scope


def test_readme_shield_lines_run_in_the_agent():
    """The README's EpisodeBudgetShield lines, spliced in right after its agent's policy."""
    # a tiny threshold, so that the shield fires within the few frames of the test
    scope = _run_with_lines_after_the_policy("EpisodeBudgetShield(", "threshold=0.8",
                                             "threshold=1e-6")
    policy, batch = scope["policy"], scope["batch"]
    assert isinstance(policy[-1], EpisodeBudgetShield)
    assert batch["shielded"].dtype == torch.bool
    assert batch["shielded"].shape == batch["next", "cost"].shape


def test_readme_ledger_lines_run_in_the_agent():
    """The README's CollectionBudgetLedger lines, spliced in right after its agent's policy."""
    # the shield fires wherever the recent cost is above 0, so that it acts in a short run; the
    # lines follow the shield's in the README, which import what they use
    scope = _run_with_lines_after_the_policy(
        "CollectionBudgetLedger(", "threshold=1.6", "threshold=1e-6",
        prefix="from tensordict.nn import TensorDictSequential\n"
               "from coxq_torchrl.modules import EpisodeBudgetShield\n")
    policy, batch, env = scope["policy"], scope["batch"], scope["env"]
    assert isinstance(policy[-1], EpisodeBudgetShield) and policy[-1].trigger == "ledger"
    ledger = env.transform[-1]
    spent = ledger.episode_cost_limit * int(ledger._begun) - ledger.budget_left
    assert int(ledger._begun) >= 4 and spent >= 0
    assert batch["budget_left"].shape == batch["next", "cost"].shape
    # the shield acted exactly where the recent cost was above 0 (or the line spent)
    fired = (batch["recent_episode_cost"] >= 1e-6 * ledger.episode_cost_limit) | (
        batch["budget_left"] <= 0)
    assert torch.equal(batch["shielded"], fired)


def test_readme_guard_lines_run_in_the_agent():
    """The README's ``algo=coxq_guard`` lines (the ledger with ``rate_start`` and the per-episode
    cap), spliced in right after its agent's policy."""
    # the rate test never fires and the cap fires on any cost paid in the episode, so that the
    # cap acts in a short run
    scope = _run_with_lines_after_the_policy(
        "rate_start=WARMUP", 'threshold=1.6, trigger="ledger",\n    episode_threshold=1.2',
        'threshold=1e6, trigger="ledger",\n    episode_threshold=1e-6',
        prefix="from tensordict.nn import TensorDictSequential\n"
               "from coxq_torchrl.modules import EpisodeBudgetShield\n"
               "from coxq_torchrl.transforms import CollectionBudgetLedger\n")
    policy, batch, env = scope["policy"], scope["batch"], scope["env"]
    ledger = env.transform[-1]
    assert ledger.rate_start == 160 and int(ledger._seen) == 240
    assert policy[-1].episode_threshold == 1e-6
    assert batch["shielded"].any()  # the toy's agent has paid by its last batch
    fired = (batch["episode_cost"] >= 1e-6 * ledger.episode_cost_limit) | (
        batch["budget_left"] <= 0)
    assert torch.equal(batch["shielded"], fired)
