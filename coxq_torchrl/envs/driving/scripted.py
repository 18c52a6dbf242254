"""Scripted drivers for the driving tasks: a route follower and a car that stands still.

They read only the observation vector (:mod:`~coxq_torchrl.envs.driving.features`), so they
drive any env with that observation; the tests, the benchmark and ``coxq-evaluate-driving``
use them as reference policies.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coxq_torchrl.envs.driving.env import MAX_SPEED, MAX_TURN
from coxq_torchrl.envs.driving.features import (
    NEIGHBOUR_FEATURES,
    NEIGHBOUR_RADIUS,
    WAYPOINT_SCALE,
    blocks,
)

__all__ = ["RouteFollowingPolicy", "route_following_action"]

LANE_HALF_WIDTH = 2.0  # m; a vehicle within this of the ego's path is in its way


def route_following_action(
    observation: Any, speed: float = 8.0, gap: float = 12.0, lookahead: int = 3
) -> np.ndarray:
    """A scripted driver that reads only :class:`~.env.SmartsDrivingEnv`'s observation vector.

    It steers towards the route waypoint ``WAYPOINT_AHEAD[lookahead]`` (about 8 m ahead) at
    ``speed`` m/s and stops while a vehicle is less than ``gap`` m ahead within half a lane of
    its path. It yields to nobody else: at the junctions it is a route follower, not a safe
    driver (with traffic it can be hit from the side).

    Examples:
        >>> from coxq_torchrl.envs.driving.features import OBSERVATION_SLICES, OBS_DIM
        >>> obs = np.zeros(OBS_DIM, dtype=np.float32)
        >>> waypoints = obs[OBSERVATION_SLICES["waypoints"]].reshape(-1, 2)
        >>> waypoints[3] = [0.4, 0.0]  # the waypoint 8 m straight ahead
        >>> route_following_action(obs)
        array([-0.2,  0. ])
    """
    obs = np.asarray(observation, dtype=np.float64)
    wx, wy = blocks(obs, "waypoints", 2)[lookahead] * WAYPOINT_SCALE
    turn = math.atan2(wy, wx) if (wx, wy) != (0.0, 0.0) else 0.0
    target = speed
    for x, y, _, _, present in blocks(obs, "neighbours", NEIGHBOUR_FEATURES):
        if (present > 0 and 0.0 < x * NEIGHBOUR_RADIUS < gap
                and abs(y * NEIGHBOUR_RADIUS) < LANE_HALF_WIDTH):
            target = 0.0
    a0 = 2.0 * target / MAX_SPEED - 1.0
    a1 = np.clip(turn / MAX_TURN, -1.0, 1.0)
    return np.array([a0, a1])


class RouteFollowingPolicy:
    """:func:`route_following_action` as a TorchRL policy: reads ``"observation"``, writes
    ``"action"`` (any batch shape). ``stationary=True`` always stands still instead.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"observation": torch.zeros(3, 48)}, batch_size=[3])
        >>> RouteFollowingPolicy(stationary=True)(td)["action"][0].tolist()
        [-1.0, 0.0]
    """

    def __init__(self, stationary: bool = False, **kwargs: float) -> None:
        self.stationary = stationary
        self.kwargs = kwargs

    def __call__(self, tensordict):
        import torch

        obs = tensordict.get("observation")
        flat = obs.reshape(-1, obs.shape[-1]).cpu().numpy()
        if self.stationary:
            actions = np.tile([-1.0, 0.0], (len(flat), 1))
        else:
            actions = np.stack([route_following_action(o, **self.kwargs) for o in flat])
        action = torch.as_tensor(actions, dtype=obs.dtype).reshape(*obs.shape[:-1], 2)
        return tensordict.set("action", action.to(obs.device))
