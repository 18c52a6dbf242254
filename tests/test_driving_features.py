"""The driving featuriser pinned: hand-built SMARTS-like observations against stored vectors.

No SMARTS needed: the featuriser reads only attributes (ego state, waypoint paths, mission
goal, neighbours), so plain namespaces stand in for SMARTS's observation. The stored vectors
were computed before the featuriser was rewritten around its slice table; they hold it bit
for bit. Refresh only for a deliberate change: ``python tests/test_driving_features.py --record``.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from coxq_torchrl.envs.driving.features import OBS_DIM, observation_vector

FIXTURE = Path(__file__).parent / "data" / "driving_features.json"


def _observation(seed: int, *, paths: int = 3, path_len: int = 40, goal: bool = True,
                 neighbours: int = 7, yaw_rate: float | None = 0.3):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-50, 50, size=3)
    heading = float(rng.uniform(-math.pi, math.pi))
    fwd = np.array([-math.sin(heading), math.cos(heading)])

    def path(offset: float, n: int):
        lateral = np.array([-fwd[1], fwd[0]]) * offset
        start = pos[:2] + lateral + rng.normal(0, 0.3, 2)
        return [NS(pos=start + fwd * k + rng.normal(0, 0.05, 2),
                   heading=heading + float(rng.normal(0, 0.05))) for k in range(n)]

    waypoint_paths = [path(3.2 * (k - 1), path_len - 7 * k) for k in range(paths)]
    if paths:
        waypoint_paths.append([])  # an empty path is skipped
    mission_goal = NS(position=NS(x=float(pos[0] + rng.uniform(-90, 90)),
                                  y=float(pos[1] + rng.uniform(-90, 90)))) if goal else NS()
    ego = NS(position=pos, heading=heading, speed=float(rng.uniform(0, 15)), yaw_rate=yaw_rate,
             mission=NS(goal=mission_goal))
    others = [NS(position=np.r_[pos[:2] + rng.uniform(-60, 60, 2), 0.0],
                 speed=float(rng.uniform(0, 20)), heading=float(rng.uniform(-math.pi, math.pi)))
              for _ in range(neighbours)]
    return NS(ego_vehicle_state=ego, waypoint_paths=waypoint_paths,
              neighborhood_vehicle_states=others)


CASES = {
    "full": {"seed": 0},
    "busy": {"seed": 1, "neighbours": 12},
    "short_route": {"seed": 2, "path_len": 12, "paths": 1},
    "no_route_no_goal": {"seed": 3, "paths": 0, "goal": False},
    "alone": {"seed": 4, "neighbours": 0, "yaw_rate": None},
}


def _features(case: str) -> np.ndarray:
    return observation_vector(_observation(**CASES[case]))


@pytest.mark.parametrize("case", sorted(CASES))
def test_features_are_bit_identical_to_the_recorded_ones(case):
    want = np.array(json.loads(FIXTURE.read_text())[case], dtype=np.float32)
    got = _features(case)
    assert got.dtype == np.float32 and got.shape == (OBS_DIM,)
    np.testing.assert_array_equal(got, want)


def test_cases_cover_the_featurisers_branches():
    data = json.loads(FIXTURE.read_text())
    busy, short, bare = (np.array(data[k]) for k in ("busy", "short_route", "no_route_no_goal"))
    assert busy[-1] == 1.0  # five neighbours present
    assert np.all(short[4:20].reshape(8, 2)[-3:] == short[4:20].reshape(8, 2)[-1])  # repeated
    assert not bare[2:23].any()


if __name__ == "__main__" and "--record" in sys.argv:
    FIXTURE.write_text(json.dumps({k: _features(k).tolist() for k in CASES}))
