"""Driving rollouts replayed against checksums recorded before the driving modules' refactor.

Needs the optional extra ``coxq-torchrl[driving]`` (skipped without SMARTS). Each case drives
the scripted route follower from a seeded reset to the end of the episode; every observation,
reward, info entry and done flag is hashed. Bit identity holds for one SMARTS/SUMO build: the
fixture records the SMARTS version and a different one skips. Refresh only for a deliberate
behaviour change: ``python tests/test_driving_rollouts.py --record``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip(
    "smarts", reason="SMARTS not installed: pip install 'coxq-torchrl[driving]' to run these"
)

from coxq_torchrl.envs.driving.env import SmartsDrivingEnv  # noqa: E402
from coxq_torchrl.envs.driving.scripted import route_following_action  # noqa: E402

pytestmark = pytest.mark.driving
FIXTURE = Path(__file__).parent / "data" / "driving_rollouts.json"
# (scenario, traffic parameters, seed)
CASES = [
    ("tjunction", {"traffic_rate": 0.0}, 0),
    ("overtaking", {}, 1),
]


def rollout(scenario: str, traffic: dict, seed: int) -> dict:
    env = SmartsDrivingEnv(scenario, seed=seed, **traffic)
    try:
        obs, info = env.reset(seed=seed)
        digest = hashlib.sha256(obs.tobytes() + repr(sorted(info.items())).encode())
        steps, rewards = 0, 0.0
        while True:
            obs, reward, terminated, truncated, info = env.step(route_following_action(obs))
            for part in (obs.tobytes(), np.float64(reward).tobytes(),
                         repr((sorted(info.items()), terminated, truncated)).encode()):
                digest.update(part)
            steps, rewards = steps + 1, rewards + reward
            if terminated or truncated:
                break
    finally:
        env.close()
    return {"sha256": digest.hexdigest(), "steps": steps, "reward": rewards}


def _key(scenario: str, traffic: dict, seed: int) -> str:
    return f"{scenario}/{json.dumps(traffic, sort_keys=True)}/{seed}"


@pytest.mark.parametrize(("scenario", "traffic", "seed"), CASES)
def test_driving_rollout_is_bit_identical_to_the_recorded_one(scenario, traffic, seed):
    data = json.loads(FIXTURE.read_text())
    if data["smarts"] != version("smarts"):
        pytest.skip(f"rollouts recorded with SMARTS {data['smarts']}, running "
                    f"{version('smarts')}.")
    assert rollout(scenario, traffic, seed) == data["cases"][_key(scenario, traffic, seed)]


if __name__ == "__main__" and "--record" in sys.argv:
    cases = {_key(*case): rollout(*case) for case in CASES}
    FIXTURE.write_text(json.dumps({"smarts": version("smarts"), "cases": cases}, indent=1))
