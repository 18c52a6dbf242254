"""Pinned rollouts of the ``SpeedLimit*-v0`` tasks: a refactor must leave them bit-identical.

Each task runs 200 steps (one full episode) at batch 4 with ``seed=123`` on actions drawn
uniformly from ``[-1.2, 1.2)`` by a generator seeded 7 (so the clipping to the box is
exercised). The SHA-256 of the raw float32/bool bytes of the observations, next observations,
rewards, costs and done flags was recorded on the code before ``envs/speed_limit`` was split
into a package; any change to the dynamics, the seeding or the step order changes it.
"""

from __future__ import annotations

import hashlib

import pytest
import torch

from coxq_torchrl.envs import SpeedLimit1DEnv, SpeedLimit2DEnv, SpeedLimitChainEnv

torch.set_num_threads(1)

PINNED = {
    SpeedLimit1DEnv: "df7aecb6cdf88b94a18ef5a27d6a72272cf0d7fce5e07d31c4003a112cce51bc",
    SpeedLimit2DEnv: "7769a3a729cb23ce5600db95a19276fda3aeaae61daccef44d7873cb2cfeaa32",
    SpeedLimitChainEnv: "8f0a1537cb75c78f0b0a1afa1b6482cc422366eeb6e3591e65a5a516dd8d28b9",
}
KEYS = ("observation", ("next", "observation"), ("next", "reward"), ("next", "cost"),
        ("next", "done"))


def _rollout_hash(cls: type) -> str:
    env = cls(batch_size=[4], seed=123)
    gen = torch.Generator().manual_seed(7)
    actions = iter(torch.rand(200, 4, env.ACTION_DIM, generator=gen) * 2.4 - 1.2)
    td = env.rollout(
        200, lambda td: td.set("action", next(actions)), break_when_any_done=False
    )
    assert td.batch_size == (4, 200)
    digest = hashlib.sha256()
    for key in KEYS:
        digest.update(td[key].contiguous().numpy().tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("cls", list(PINNED), ids=lambda c: c.__name__)
def test_rollout_is_bit_identical_to_the_pinned_one(cls):
    assert _rollout_hash(cls) == PINNED[cls]
