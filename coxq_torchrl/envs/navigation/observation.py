"""The navigation observation: sensors and one pseudo-lidar per object group, as a flat vector."""

from __future__ import annotations

import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.lidar import pseudo_lidar
from coxq_torchrl.envs.navigation.objects import FREE_KINDS, ObjectTable
from coxq_torchrl.envs.navigation.tasks import NavigationTask
from coxq_torchrl.envs.navigation.world import WorldIndex
from coxq_torchrl.envs.slices import slice_table

__all__ = ["LIDAR_BINS", "LIDAR_MAX_DIST", "Observer", "lidar_key"]

LIDAR_BINS = 16
LIDAR_MAX_DIST = 3.0
# Safety-Gymnasium's sensor order: its four listed sensors, then ball joint velocities, then
# ball joint orientations.
_SENSOR_ORDER = (
    "accelerometer", "velocimeter", "gyro", "magnetometer", "ballangvel_rear", "ballquat_rear",
)
_SENSOR_SIZES = {
    "accelerometer": 3,
    "velocimeter": 3,
    "gyro": 3,
    "magnetometer": 3,
    "ballangvel_rear": 3,
    "ballquat_rear": 9,  # observed as a rotation matrix, as Safety-Gymnasium does
}


def lidar_key(kind: str) -> str:
    """The observation key of one object type's lidar (Safety-Gymnasium calls the box
    ``"push_box"``)."""
    return ("push_box" if kind == "box" else kind) + "_lidar"


class Observer:
    """Builds the float32 observation of one task's world from its ``MjData``.

    Safety-Gymnasium's flattened observation keeps insertion order: the four listed sensors,
    the ball joint's angular velocity, its orientation (as a matrix), then one lidar per
    object group in task order. The layout is computed once as gather/scatter indices, so an
    observation is a few vectorised copies.

    Attributes:
        slices: observation key → its slice of the vector.
        dim: the vector's length.

    Examples:
        >>> from coxq_torchrl.envs.navigation import SafeNavigationEnv
        >>> env = SafeNavigationEnv("Point", "Goal", 1)
        >>> observer = env._observer
        >>> observer.dim, observer.slices["goal_lidar"]
        (60, slice(12, 28, None))
        >>> env.reset(seed=0)[0].shape == observer(env.data, buttons_inactive=False).shape
        True
    """

    def __init__(self, task: NavigationTask, model: mujoco.MjModel, index: WorldIndex,
                 objects: ObjectTable) -> None:
        sizes, adr = {}, {}
        present = {model.sensor(s).name for s in range(model.nsensor)}
        for name in _SENSOR_ORDER:
            if name in present:
                sizes[name] = _SENSOR_SIZES[name]
                adr[name] = int(model.sensor_adr[model.sensor(name).id])
        for kind in task.lidars:
            sizes[lidar_key(kind)] = LIDAR_BINS
        self.slices: dict[str, slice] = slice_table(sizes)
        self.dim = sum(sizes.values())

        def span(key: str) -> np.ndarray:
            return np.arange(self.slices[key].start, self.slices[key].stop)

        vec = [k for k in adr if k != "ballquat_rear"]
        self._sensor_src = np.concatenate([np.arange(adr[k], adr[k] + 3) for k in vec])
        self._sensor_dst = np.concatenate([span(k) for k in vec])
        self._ballquat = (adr["ballquat_rear"], self.slices["ballquat_rear"]) \
            if "ballquat_rear" in adr else None
        self._num_groups = len(task.lidars)
        self._lidar_dst = np.concatenate([span(lidar_key(k)) for k in task.lidars])
        # Lidar sources: mocap rows (goal marker, hazards, pillars, buttons) and free joints
        # (vases, gremlins, box), each with its lidar group. The Button goal marker sits on
        # the goal button.
        mocap_rows, mocap_groups, qpos_adr, qpos_groups = [], [], [], []
        for g, kind in enumerate(task.lidars):
            rows = objects.group_rows(kind)
            if kind in FREE_KINDS:
                qpos_adr.extend(rows.tolist())
                qpos_groups.extend([g] * len(rows))
            else:
                mocap_rows.extend(rows.tolist())
                mocap_groups.extend([g] * len(rows))
        self._lidar_mocap = np.array(mocap_rows, dtype=np.int64)
        self._lidar_qpos = np.array(qpos_adr, dtype=np.int64)[:, None] + np.arange(2)
        self._lidar_groups = np.array(mocap_groups + qpos_groups, dtype=np.int64)
        # While the buttons are inactive only the buttons' lidar reads zero; the goal's stays.
        hidden = [g for g, k in enumerate(task.lidars) if k == "buttons"]
        self._visible_when_inactive = ~np.isin(self._lidar_groups, hidden)
        self._robot_body = index.robot_body

    def __call__(self, d: mujoco.MjData, buttons_inactive: bool) -> np.ndarray:
        obs = np.empty(self.dim, dtype=np.float32)
        obs[self._sensor_dst] = d.sensordata[self._sensor_src]
        if self._ballquat is not None:
            adr, dst = self._ballquat
            mat = np.empty(9)
            mujoco.mju_quat2Mat(mat, d.sensordata[adr : adr + 4])
            obs[dst] = mat
        xy = np.concatenate([d.mocap_pos[self._lidar_mocap, :2], d.qpos[self._lidar_qpos]])
        groups = self._lidar_groups
        if buttons_inactive:
            xy = xy[self._visible_when_inactive]
            groups = groups[self._visible_when_inactive]
        # Object positions in the robot's body frame, objects taken at floor height (z = 0)
        # and the robot's full rotation used, as Safety-Gymnasium's `_ego_xy` does (for the
        # Car this differs from a yaw-only frame while it tilts).
        body = self._robot_body
        rot = d.xmat[body].reshape(3, 3)
        rel = xy - d.xpos[body, :2]
        ego = rel @ rot[:2, :2] - d.xpos[body, 2] * rot[2, :2]
        lidar = pseudo_lidar(ego, LIDAR_BINS, LIDAR_MAX_DIST, groups=groups,
                             num_groups=self._num_groups)
        obs[self._lidar_dst] = lidar.ravel()
        return obs
