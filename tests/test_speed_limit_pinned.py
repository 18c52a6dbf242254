"""Pinned rollouts of the ``SpeedLimit*-v0`` tasks: a refactor must reproduce them.

Each task runs 200 steps (one full episode) at batch 4 with ``seed=123`` on actions drawn
uniformly from ``[-1.2, 1.2)`` by a generator seeded 7 (so the clipping to the box is
exercised). The observations, rewards, costs and done flags of every step are stored in
``data/speed_limit_rollouts.npz``; any change to the dynamics, the seeding or the step order
moves them far beyond the tolerance.

The floats are compared at a tolerance, not bit for bit: torch's elementwise kernels round
differently by CPU (its scalar kernels move SpeedLimit2D's values by one float32 rounding,
6e-8, from its AVX2 and AVX-512 ones), so one recording serves every machine. Refresh only for a
deliberate behaviour change: ``python tests/test_speed_limit_pinned.py --record``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from coxq_torchrl.envs import SpeedLimit1DEnv, SpeedLimit2DEnv, SpeedLimitChainEnv

FIXTURE = Path(__file__).parent / "data" / "speed_limit_rollouts.npz"
TASKS = (SpeedLimit1DEnv, SpeedLimit2DEnv, SpeedLimitChainEnv)
KEYS = (("next", "observation"), ("next", "reward"), ("next", "cost"), ("next", "done"))
# A few float32 roundings of values of order 1; the rollouts do not amplify them (measured).
RTOL, ATOL = 1e-5, 1e-6


def _rollout(cls: type) -> dict[str, np.ndarray]:
    torch.set_num_threads(1)
    env = cls(batch_size=[4], seed=123)
    gen = torch.Generator().manual_seed(7)
    actions = iter(torch.rand(200, 4, env.ACTION_DIM, generator=gen) * 2.4 - 1.2)
    td = env.rollout(
        200, lambda td: td.set("action", next(actions)), break_when_any_done=False
    )
    assert td.batch_size == (4, 200)
    out = {f"{cls.__name__}/{'.'.join(key)}": td[key].numpy() for key in KEYS}
    out[f"{cls.__name__}/observation"] = td["observation"][:, 0].numpy()  # the resets
    return out


@pytest.fixture(scope="module")
def recorded() -> dict[str, np.ndarray]:
    with np.load(FIXTURE, allow_pickle=False) as data:
        return dict(data)


@pytest.mark.parametrize("cls", TASKS, ids=lambda c: c.__name__)
def test_rollout_matches_the_pinned_one(cls, recorded):
    got = _rollout(cls)
    for name, value in got.items():
        want = recorded[name]
        assert value.dtype == want.dtype and value.shape == want.shape, name
        if value.dtype == np.bool_:
            np.testing.assert_array_equal(value, want, err_msg=name)
        else:
            np.testing.assert_allclose(value, want, rtol=RTOL, atol=ATOL, err_msg=name)


def test_the_pinned_rollouts_exercise_what_they_pin(recorded):
    # Episodes end inside the 200 steps on at least one task, and every task's rewards move.
    assert any(recorded[f"{c.__name__}/next.done"].any() for c in TASKS)
    for cls in TASKS:
        assert np.ptp(recorded[f"{cls.__name__}/next.reward"]) > 0.1


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    np.savez_compressed(FIXTURE, **{k: v for c in TASKS for k, v in _rollout(c).items()})
