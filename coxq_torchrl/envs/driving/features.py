"""The driving observation: SMARTS's ego view as a 48-d float32 vector, by a table of slices.

All features are in the ego frame (x forward, y left). :data:`OBSERVATION_SLICES` names each
block of the vector; the scripted drivers and the tests read it through that table.

========================= ====== ===========================================================
key                       dims   content
========================= ====== ===========================================================
``speed``                 1      ego speed / 20
``yaw_rate``              1      yaw rate (rad/s)
``lateral_offset``        1      lateral offset of the ego from the nearest route waypoint / 2
``heading_error``         1      heading error to that waypoint (rad)
``waypoints``             16     8 route waypoints ``(x, y) / 20`` about 1, 3, 5, 8, 12, 16,
                                 22 and 30 m ahead on the ego's lane of the mission route
                                 (the last one repeated where the route ends)
``goal``                  2      the mission goal ``(x, y) / 100``
``goal_distance``         1      its distance / 100
``neighbours``            25     the 5 nearest other vehicles within 50 m, nearest first:
                                 ``(x / 50, y / 50, vx / 20, vy / 20, present)`` with
                                 relative velocity; absent ones are 0
========================= ====== ===========================================================
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coxq_torchrl.envs.slices import slice_table

__all__ = [
    "NEIGHBOUR_FEATURES",
    "NEIGHBOUR_RADIUS",
    "NUM_NEIGHBOURS",
    "OBSERVATION_SLICES",
    "OBS_DIM",
    "WAYPOINT_AHEAD",
    "WAYPOINT_SCALE",
    "blocks",
    "forward",
    "observation_vector",
    "wrap_angle",
]

WAYPOINT_AHEAD = (1, 3, 5, 8, 12, 16, 22, 30)  # indices into the 1-m-spaced route waypoints
NUM_NEIGHBOURS = 5
NEIGHBOUR_FEATURES = 5  # x, y, vx, vy, present
NEIGHBOUR_RADIUS = 50.0  # m; also the neighbours' position scale
SPEED_SCALE = 20.0  # m/s; the ego's speed and the neighbours' relative velocities
LATERAL_SCALE = 2.0  # m
WAYPOINT_SCALE = 20.0  # m
GOAL_SCALE = 100.0  # m

OBSERVATION_SLICES: dict[str, slice] = slice_table({
    "speed": 1,
    "yaw_rate": 1,
    "lateral_offset": 1,
    "heading_error": 1,
    "waypoints": 2 * len(WAYPOINT_AHEAD),
    "goal": 2,
    "goal_distance": 1,
    "neighbours": NEIGHBOUR_FEATURES * NUM_NEIGHBOURS,
})
OBS_DIM = OBSERVATION_SLICES["neighbours"].stop  # 48


def wrap_angle(angle: float) -> float:
    """``angle`` in ``[-pi, pi)``."""
    return (angle + math.pi) % (2 * math.pi) - math.pi


def forward(heading: float) -> np.ndarray:
    """The unit vector a SMARTS heading faces: 0 faces north (+y), turning counter-clockwise."""
    return np.array([-math.sin(heading), math.cos(heading)])


def blocks(vector: np.ndarray, key: str, width: int) -> np.ndarray:
    """One block of an observation as rows of ``width`` (``"waypoints"``: ``(8, 2)``), a view."""
    return vector[OBSERVATION_SLICES[key]].reshape(-1, width)


def observation_vector(obs: Any) -> np.ndarray:
    """The float32 feature vector of one SMARTS observation (unformatted, of the ego agent)."""
    S = OBSERVATION_SLICES
    ego = obs.ego_vehicle_state
    pos = np.asarray(ego.position[:2], dtype=np.float64)
    heading = float(ego.heading)
    fwd = forward(heading)
    left = np.array([-fwd[1], fwd[0]])

    def local(p) -> np.ndarray:
        d = np.asarray(p[:2], dtype=np.float64) - pos
        return np.array([d @ fwd, d @ left])

    out = np.zeros(OBS_DIM, dtype=np.float64)
    out[S["speed"]] = float(ego.speed) / SPEED_SCALE
    out[S["yaw_rate"]] = float(ego.yaw_rate or 0.0)
    paths = [p for p in (obs.waypoint_paths or []) if p]
    if paths:
        # The ego's lane: the path whose first waypoint is nearest.
        path = min(paths, key=lambda p: float(np.sum((p[0].pos[:2] - pos) ** 2)))
        first = path[0]
        out[S["lateral_offset"]] = local(first.pos)[1] / LATERAL_SCALE
        out[S["heading_error"]] = wrap_angle(float(first.heading) - heading)
        waypoints = blocks(out, "waypoints", 2)
        for k, idx in enumerate(WAYPOINT_AHEAD):
            waypoints[k] = local(path[min(idx, len(path) - 1)].pos) / WAYPOINT_SCALE
    goal = getattr(ego.mission.goal, "position", None)
    if goal is not None:
        g = local((goal.x, goal.y))
        out[S["goal"]] = g / GOAL_SCALE
        out[S["goal_distance"]] = float(np.hypot(*g)) / GOAL_SCALE
    v_ego = float(ego.speed) * fwd
    neighbours = []
    for nv in obs.neighborhood_vehicle_states or ():
        rel = local(nv.position)
        dist = float(np.hypot(*rel))
        if dist <= NEIGHBOUR_RADIUS:
            dv = float(nv.speed) * forward(float(nv.heading)) - v_ego
            neighbours.append((dist, rel, np.array([dv @ fwd, dv @ left])))
    neighbours.sort(key=lambda n: n[0])
    rows = blocks(out, "neighbours", NEIGHBOUR_FEATURES)
    for k, (_, rel, dv) in enumerate(neighbours[:NUM_NEIGHBOURS]):
        rows[k] = [*(rel / NEIGHBOUR_RADIUS), *(dv / SPEED_SCALE), 1.0]
    return out.astype(np.float32)
