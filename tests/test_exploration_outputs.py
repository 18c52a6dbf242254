"""COXExplorationModule's outputs replayed against checksums recorded from a fixed version.

For seeded critics and states (unit and scaled action bounds; the hand-written gradient path
and the autograd one; modes ``cox``, ``optimistic`` and ``none`` and the navigation and
driving presets; batches ``()``, ``(1,)`` and ``(16,)``, with and without a δ entry), one
seeded call under ``ExplorationType.RANDOM`` and one under ``DETERMINISTIC`` are hashed: the
action, ``loc``, ``scale`` and every ``("cox", ...)`` diagnostic, with their dtypes and
shapes. The stored hashes pin the module's numbers bit for bit, so a refactor of its code
must leave them alone.

Bit identity holds for one torch build on one kind of CPU kernel: there is one fixture per
CPU capability (``torch.backends.cpu.get_cpu_capability()``: ``AVX512``, ``AVX2``), each
recording the torch version it was made with; a different version, or a capability without a
fixture, skips. Refresh (or add) the fixture of this machine's capability only for a
deliberate numerical change: ``python tests/test_exploration_outputs.py --record``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import pytest
import torch
from autograd_critics import AutogradCritics
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from coxq_torchrl.modules import COXExplorationModule, make_quantile_critic, make_tanh_normal_actor
from coxq_torchrl.objectives import TQCCostLoss

CAPABILITY = torch.backends.cpu.get_cpu_capability()
FIXTURE = Path(__file__).parent / "data" / f"exploration_outputs_{CAPABILITY}.json"
OBS, ACT, M, N = 3, 2, 4, 2
PRESETS = {
    "cox": {"mode": "cox"},
    "optimistic": {"mode": "optimistic"},
    "none": {"mode": "none"},
    "driving": {"mode": "cox", "mgda": "always", "rising_step": "zero", "cost_lb_tail": "lower"},
    "navigation": {"mode": "cox", "bounds_std": "sample", "reward_ub_spread": "per_slot",
                   "cap_bound": "mean", "rectify": "alm", "reward_ub_fraction": 0.5,
                   "cap_limit": 0.1},
    "orac": {"mode": "optimistic", "cost_lb_tail": "lower", "cost_lb_fraction": 0.25},
}
BATCHES = ((), (1,), (16,))


def _setup(scaled: bool):
    torch.manual_seed(1)
    spec = (Bounded(torch.tensor([-2.0, 0.0]), torch.tensor([0.5, 3.0]), (ACT,)) if scaled
            else Bounded(-1, 1, (ACT,)))
    actor = make_tanh_normal_actor(OBS, spec, num_cells=[16])
    critic = lambda: make_quantile_critic(OBS, ACT, M, num_cells=[16, 16])  # noqa: E731
    # d = 0.05: a few states of the 16 are over the cap, so both branches of step 3 run.
    loss = TQCCostLoss(actor, critic(), critic(), cost_limit=0.05, num_qvalue_nets=N,
                       num_quantiles=M, top_quantiles_to_drop_per_net=1,
                       bottom_cost_quantiles_to_drop_per_net=1, cvar_fraction=0.5,
                       lambda_init=0.7)
    return actor, loss


def _digest(out: TensorDict) -> str:
    digest = hashlib.sha256()
    for key in sorted(out.keys(True, True), key=str):
        value = out.get(key).contiguous()
        digest.update(f"{key}{value.dtype}{tuple(value.shape)}".encode())
        digest.update(value.view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def record(scaled: bool, critics: str) -> dict[str, str]:
    """Hashes of every preset, batch, δ source and exploration type for one setup."""
    actor, loss = _setup(scaled)
    source = loss if critics == "loss" else AutogradCritics(loss)
    hashes = {}
    for preset, kwargs in PRESETS.items():
        policy = COXExplorationModule(actor, source, delta=0.8, **kwargs)
        assert (policy._vjps is not None) == (critics == "loss")
        for batch in BATCHES:
            for with_delta in (False, True):
                torch.manual_seed(100 + sum(batch) + len(batch))
                td = TensorDict(observation=torch.randn(*batch, OBS) * 2, batch_size=batch)
                if with_delta:
                    td["cox_delta"] = torch.rand(*batch, 1) * 2
                for kind in (ExplorationType.RANDOM, ExplorationType.DETERMINISTIC):
                    torch.manual_seed(7)
                    with set_exploration_type(kind), torch.no_grad():
                        out = policy(td.clone())
                    hashes[f"{preset}/{list(batch)}/delta={with_delta}/{kind.name}"] = (
                        _digest(out.exclude("observation", "cox_delta")))
    return hashes


SETUPS = [(scaled, critics) for scaled in (False, True) for critics in ("loss", "autograd")]


def _load() -> dict:
    if not FIXTURE.exists():
        pytest.skip(f"no fixture recorded on a CPU with capability {CAPABILITY} "
                    f"(record one: python tests/test_exploration_outputs.py --record)")
    fixture = json.loads(FIXTURE.read_text())
    assert fixture["cpu_capability"] == CAPABILITY
    if fixture["torch"] != torch.__version__:
        pytest.skip(f"fixture made with torch {fixture['torch']}, running {torch.__version__}")
    return fixture


@pytest.mark.parametrize(("scaled", "critics"), SETUPS)
def test_outputs_match_the_recorded_checksums(scaled, critics):
    expected = _load()["cases"][f"scaled={scaled}/{critics}"]
    got = record(scaled, critics)
    assert got.keys() == expected.keys()
    assert [k for k in got if got[k] != expected[k]] == []


def test_fixture_covers_states_over_and_under_the_cap():
    # The recorded batch of 16 has states on both sides of the cap (else the pin is weaker).
    actor, loss = _setup(False)
    policy = COXExplorationModule(actor, loss, delta=0.8, mode="cox")
    torch.manual_seed(100 + 16 + 1)
    td = TensorDict(observation=torch.randn(16, OBS) * 2, batch_size=[16])
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        violated = policy(td)["cox", "cap_violated"]
    assert violated.any() and not violated.all()


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    torch.set_num_threads(1)
    cases = {f"scaled={s}/{c}": record(s, c) for s, c in SETUPS}
    FIXTURE.write_text(json.dumps({"torch": torch.__version__, "cpu_capability": CAPABILITY,
                                   "cases": cases}, indent=1) + "\n")
