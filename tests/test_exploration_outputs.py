"""COXExplorationModule's outputs replayed against values recorded from a fixed version.

For seeded critics and states (unit and scaled action bounds; the hand-written gradient path
and the autograd one; modes ``cox``, ``optimistic`` and ``none`` and the navigation, driving and
ORAC presets; batches ``()``, ``(1,)`` and ``(16,)``, with and without a δ entry), one seeded
call under ``ExplorationType.RANDOM`` and one under ``DETERMINISTIC`` are recorded: the action,
``loc``, ``scale`` and every ``("cox", ...)`` diagnostic, with their dtypes and shapes. A refactor
of the module must reproduce them.

One fixture serves every CPU. The bits of a float32 result depend on which kernels compute it
(the SIMD width torch dispatches to, MKL's code path, AMX on recent Xeons), so the floats are
compared at a tolerance about four thousand float32 roundings wide (``RTOL``, ``ATOL``), far below
the size of any change to the method's arithmetic; the boolean diagnostics (cap violated, MGDA
active) must match exactly. Refresh the fixture only for a deliberate numerical change:
``python tests/test_exploration_outputs.py --record``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from autograd_critics import AutogradCritics
from conftest import coxq_loss_of
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from coxq_torchrl.modules import COXExplorationModule

FIXTURE = Path(__file__).parent / "data" / "exploration_outputs.json"
# float32's machine epsilon is 1.2e-7. Most recorded values move by a few of its multiples from
# one CPU kernel to another; the largest moves measured are 2.5e-5 relative between torch's
# scalar and AVX2/AVX-512 kernels (ATEN_CPU_CAPABILITY=default) and 5.8e-5 between MKL's
# conservative and AVX-512 paths (MKL_CBWR=COMPATIBLE): Lemma 2's step r/s where s is small, and
# the actions it shifts. RTOL is about 9x the larger; any change to a bound, a step or a
# projection moves the outputs by orders of magnitude more.
RTOL, ATOL = 5e-4, 1e-5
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
SETUPS = [(scaled, critics) for scaled in (False, True) for critics in ("loss", "autograd")]


def _setup(scaled: bool):
    spec = (Bounded(torch.tensor([-2.0, 0.0]), torch.tensor([0.5, 3.0]), (ACT,)) if scaled
            else Bounded(-1, 1, (ACT,)))
    # conftest's small loss (N = 2 critics of M = 4 quantiles, CVaR over the upper half) with
    # 16x16 critics. d = 0.05: a few states of the 16 are over the cap, so both branches of
    # step 3 run.
    loss = coxq_loss_of(seed=1, obs_dim=OBS, spec=spec, hidden=[16], critic_hidden=[16, 16],
                        q_cost_limit=0.05, num_qvalue_nets=N, num_quantiles=M, lambda_init=0.7)
    return loss.actor_network, loss


def _entries(out: TensorDict) -> dict[str, dict]:
    """Every output entry as ``{dtype, shape, values}``, floats in float32's shortest repr."""
    entries = {}
    for key in sorted(out.keys(True, True), key=str):
        value = out.get(key).detach()
        flat = value.reshape(-1).numpy()
        if value.dtype == torch.bool:
            values = [int(v) for v in flat]
        else:
            values = [float(np.format_float_positional(v, unique=True)) for v in flat]
        name = key if isinstance(key, str) else ".".join(key)
        entries[name] = {"dtype": str(value.dtype), "shape": list(value.shape),
                             "values": values}
    return entries


def record(scaled: bool, critics: str) -> dict[str, dict]:
    """The outputs of every preset, batch, δ source and exploration type for one setup."""
    actor, loss = _setup(scaled)
    source = loss if critics == "loss" else AutogradCritics(loss)
    cases = {}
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
                    cases[f"{preset}/{list(batch)}/delta={with_delta}/{kind.name}"] = (
                        _entries(out.exclude("observation", "cox_delta")))
    return cases


def _mismatches(got: dict, expected: dict) -> list[str]:
    """One line per entry that differs from the record beyond the stated tolerance."""
    bad = []
    for case, entries in expected.items():
        if got[case].keys() != entries.keys():
            bad.append(f"{case}: keys {sorted(got[case])} != {sorted(entries)}")
            continue
        for key, want in entries.items():
            have = got[case][key]
            if (have["dtype"], have["shape"]) != (want["dtype"], want["shape"]):
                bad.append(f"{case} {key}: {have['dtype']}{have['shape']} "
                           f"!= {want['dtype']}{want['shape']}")
                continue
            a, b = np.asarray(have["values"]), np.asarray(want["values"])
            if want["dtype"] == "torch.bool":
                ok = np.array_equal(a, b)
            else:
                ok = np.allclose(a, b, rtol=RTOL, atol=ATOL)
            if not ok:
                err = np.abs(a - b).max() if a.size else 0.0
                bad.append(f"{case} {key}: max abs difference {err:.3g}")
    return bad


@pytest.fixture(scope="module")
def fixture() -> dict:
    return json.loads(FIXTURE.read_text())


@pytest.mark.parametrize(("scaled", "critics"), SETUPS)
def test_outputs_match_the_recorded_values(fixture, scaled, critics):
    torch.set_num_threads(1)
    expected = fixture["cases"][f"scaled={scaled}/{critics}"]
    got = record(scaled, critics)
    assert got.keys() == expected.keys()
    assert _mismatches(got, expected) == []


def test_the_comparison_catches_a_change_of_one_part_in_a_thousand(fixture):
    # The tolerance must not hide a real change: move one recorded loc by 1e-3 relative.
    expected = fixture["cases"]["scaled=False/loss"]
    got = json.loads(json.dumps(expected))
    case = got["cox/[16]/delta=False/RANDOM"]
    case["loc"]["values"] = [v * (1 + 1e-3) + 1e-4 for v in case["loc"]["values"]]
    assert [line.split(":")[0] for line in _mismatches(got, expected)] == [
        "cox/[16]/delta=False/RANDOM loc"]
    case["cox.cap_violated"]["values"][0] ^= 1
    assert len(_mismatches(got, expected)) == 2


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
    FIXTURE.write_text(json.dumps({"torch": torch.__version__, "cases": cases}) + "\n")
