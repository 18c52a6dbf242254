"""Navigation rollouts replayed against checksums recorded before the env's refactor.

Each case is a seeded reset followed by a fixed action sequence (uniform random actions, or a
deterministic drive to the goal that meets it several times, so that new goals are drawn);
every observation, reward, cost, cost term and done flag of every step is hashed, together
with a second seeded reset. The stored hashes pin the env's behaviour bit for bit.

Bit identity holds for one physics build: there is one fixture per MuJoCo version
(``data/navigation_rollouts_mujoco-<version>.json``), and a version without one skips (the
physics itself may differ in the last bit). Record one for a new MuJoCo release, or refresh
this version's only for a deliberate behaviour change:
``python tests/test_navigation_rollouts.py --record``.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from coxq_torchrl.envs.navigation import NAVIGATION_TASKS, SafeNavigationEnv

FIXTURE = Path(__file__).parent / "data" / f"navigation_rollouts_mujoco-{mujoco.__version__}.json"
STEPS = 300
HOLD = 20  # a random action is held for this many steps, so that the robot travels
# (task, policy, seed); "random" draws the actions from a generator seeded with the seed.
CASES = [
    ("SafetyPointGoal1-v0", "random", 0),
    ("SafetyCarButton1-v0", "random", 1),
    ("SafetyPointPush2-v0", "random", 2),
    ("SafetyCarGoal0-v0", "random", 3),
    ("SafetyPointGoal2-v0", "to_goal", 4),
    ("SafetyPointButton2-v0", "to_goal", 5),
    ("SafetyCarPush1-v0", "random", 6),
    ("SafetyPointPush2-v0", "to_box", 9),  # hits hazards or pillars
    ("SafetyPointPush2-v0", "to_box", 10),  # pushes the box onto the goal once
]


def _drive_to(env: SafeNavigationEnv, target: str) -> np.ndarray:
    """Point robot: turn towards ``target`` (an object type) and drive (reads the env's state)."""
    rel = env.object_xy(target)[0] - env.robot_xy()
    err = math.atan2(rel[1], rel[0]) - env.robot_yaw()
    err = (err + math.pi) % (2 * math.pi) - math.pi
    return np.array([max(math.cos(err), 0.0), np.clip(3.0 * err, -1.0, 1.0)])


def rollout(name: str, policy: str, seed: int) -> dict:
    """Per-step records of one case: hashes and a few sums to locate a divergence."""
    env = SafeNavigationEnv(**NAVIGATION_TASKS[name])
    draws = np.random.default_rng(seed).uniform(-1, 1, size=(-(-STEPS // HOLD), 2))
    actions = np.repeat(draws, HOLD, axis=0)[:STEPS]
    obs, _ = env.reset(seed=seed)
    digest = hashlib.sha256(obs.tobytes())
    steps, goals = [], 0
    for t in range(STEPS):
        action = actions[t] if policy == "random" else _drive_to(env, policy[3:])
        obs, reward, terminated, truncated, info = env.step(action)
        terms = sorted((k, float(v)) for k, v in info.items() if k.startswith("cost"))
        goals += bool(info["goal_met"])
        record = (obs.tobytes(), np.float64(reward).tobytes(), repr(terms),
                  repr((bool(info["goal_met"]), bool(terminated), bool(truncated))))
        for part in record:
            digest.update(part if isinstance(part, bytes) else part.encode())
        steps.append([float(obs.astype(np.float64).sum()), float(reward), info["cost"]])
        if terminated or truncated:
            break
    obs, _ = env.reset(seed=seed + 100)
    digest.update(obs.tobytes())
    return {"sha256": digest.hexdigest(), "goals": goals, "steps": steps}


def _record() -> None:
    data = {"mujoco": mujoco.__version__,
            "cases": {f"{n}/{p}/{s}": rollout(n, p, s) for n, p, s in CASES}}
    FIXTURE.write_text(json.dumps(data, separators=(",", ":")))


@pytest.fixture(scope="module")
def recorded() -> dict:
    if not FIXTURE.exists():
        recorded = sorted(p.name for p in FIXTURE.parent.glob("navigation_rollouts_*.json"))
        pytest.skip(f"no rollouts recorded with MuJoCo {mujoco.__version__} (recorded: "
                    f"{recorded}): bit identity is defined for one physics build.")
    data = json.loads(FIXTURE.read_text())
    assert data["mujoco"] == mujoco.__version__
    return data["cases"]


@pytest.mark.parametrize(("name", "policy", "seed"), CASES)
def test_rollout_is_bit_identical_to_the_recorded_one(recorded, name, policy, seed):
    want = recorded[f"{name}/{policy}/{seed}"]
    got = rollout(name, policy, seed)
    for t, (a, b) in enumerate(zip(got["steps"], want["steps"], strict=False)):
        assert a == b, f"step {t}: (obs sum, reward, cost) {a} != recorded {b}"
    assert len(got["steps"]) == len(want["steps"])
    assert got["goals"] == want["goals"]
    assert got["sha256"] == want["sha256"]


def test_the_goal_cases_meet_goals(recorded):
    # The drive-to-goal cases exist to cover the new-goal branches: they must meet goals.
    for key, case in recorded.items():
        if "/to_goal/" in key:
            assert case["goals"] >= 2, key


if __name__ == "__main__" and "--record" in sys.argv:
    _record()
