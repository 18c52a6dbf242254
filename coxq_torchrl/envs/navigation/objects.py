"""Where the navigation objects are: placing them in the compiled world and reading them back.

Every object is an :class:`~coxq_torchrl.envs.navigation.tasks.ObjectId` ``(kind, index)``;
its name (``"hazards3"``) is only the key of the model's bodies and of the layout sampler.
Three mechanisms move objects: mocap bodies (hazards, pillars, buttons, the goal marker),
free joints (vases, the push box) and the gremlins, free boxes welded to mocap targets that
circle their placed position.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.tasks import (
    GREMLIN_TRAVEL,
    PILLAR_HALF_HEIGHT,
    ROBOT_ID,
    ROBOT_KEEPOUT,
    NavigationTask,
    ObjectId,
)
from coxq_torchrl.envs.navigation.world import GREMLIN_TARGET, WorldIndex, rest_sink

__all__ = ["FREE_KINDS", "Gremlins", "ObjectTable", "yaw_quat"]

HAZARD_Z = 0.02
FREE_KINDS = ("vases", "gremlins", "box")  # moved by physics through free joints; others mocap


def yaw_quat(yaw: float) -> np.ndarray:
    """The quaternion of a rotation by ``yaw`` about the world's z axis."""
    return np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])


def _rows(table: dict[str, int], ids: list[ObjectId]) -> np.ndarray:
    return np.array([table[o.name] for o in ids], dtype=np.int64)


class Gremlins:
    """The gremlins' circling targets and their welded boxes.

    Every gremlin's target circles its own layout position (radius 0.35 m, 1 rad/s of
    simulated time, all in phase), as Safety-Gymnasium moves it before each physics step.
    """

    def __init__(self, task: NavigationTask, index: WorldIndex, data: mujoco.MjData) -> None:
        group = task.group("gremlins")
        n = group.num if group else 0
        self.num = n
        ids = np.array([index.mocap[f"{GREMLIN_TARGET}{i}"] for i in range(n)], dtype=np.int64)
        self.target_rows = ids
        # A view of the targets' x-y rows (MjData's buffers never move), written before every
        # physics step; a slice, as the targets are consecutive mocap rows by construction.
        if n and not np.array_equal(ids, np.arange(ids[0], ids[0] + n)):
            raise RuntimeError(f"gremlin targets are not consecutive mocap rows: {ids}.")
        self.target_xy = data.mocap_pos[int(ids[0]) : int(ids[-1]) + 1, :2] if n else None
        members = group.ids() if group else []
        self.qpos = _rows(index.free_qpos, members)
        self.qvel = _rows(index.free_qvel, members)
        self.centres = np.zeros((n, 2))
        self.yaws = np.zeros(n)
        # Safety-Gymnasium's target sits at z = size and holds its box one size higher: the box
        # floats at z = 2 size (0.2), its bottom at the robot's mid-height.
        self.z = 2 * group.size if group else 0.0

    def targets(self, t: np.ndarray) -> np.ndarray:
        """The targets' x-y positions ``(len(t), num, 2)`` at simulated times ``t``."""
        return self.centres[None] + GREMLIN_TRAVEL * np.stack(
            [np.sin(t), np.cos(t)], axis=1
        )[:, None]

    def put(self, data: mujoco.MjData) -> None:
        """Targets to their place on the circle, and each box on its target, at rest."""
        if self.num == 0:
            return
        t = data.time
        offset = GREMLIN_TRAVEL * np.array([math.sin(t), math.cos(t)])
        data.mocap_pos[self.target_rows, :2] = self.centres + offset
        data.mocap_pos[self.target_rows, 2] = self.z
        for k, a, v, yaw in zip(self.target_rows, self.qpos, self.qvel, self.yaws, strict=True):
            quat = yaw_quat(yaw)
            data.mocap_quat[k] = quat
            data.qpos[a : a + 3] = data.mocap_pos[k]
            data.qpos[a + 3 : a + 7] = quat
            data.qvel[v : v + 6] = 0.0


class ObjectTable:
    """The objects of one task in placement order, and their poses in one model's data.

    Attributes:
        ids: the robot and every object, in Safety-Gymnasium's placement order.
        by_name: name → id.
        keepouts: name → placement keep-out (the layout sampler's input, in placement order).
        gremlins: the gremlins' state (:class:`Gremlins`).

    Examples:
        >>> from coxq_torchrl.envs.navigation import SafeNavigationEnv
        >>> table = SafeNavigationEnv("Point", "Push", 1)._objects
        >>> [o.name for o in table.ids]
        ['robot', 'goal', 'hazards0', 'hazards1', 'pillars0', 'box']
    """

    def __init__(self, task: NavigationTask, model: mujoco.MjModel, index: WorldIndex,
                 data: mujoco.MjData, robot_qpos: int) -> None:
        self.task, self.model, self.index, self.data = task, model, index, data
        self.ids: list[ObjectId] = [ROBOT_ID]
        self.keepouts: dict[str, float] = {ROBOT_ID.name: ROBOT_KEEPOUT}
        for group in task.groups:
            self.ids.extend(group.ids())
            self.keepouts.update({name: group.keepout for name in group.names()})
        self.by_name = {o.name: o for o in self.ids}
        self.robot_qpos = robot_qpos
        self.free_robot = task.robot == "Car"
        self.gremlins = Gremlins(task, index, data)
        goal = task.group("goal")
        buttons = task.group("buttons")
        # Mocap heights: the goal marker stands size/2 high, 1 cm above the floor (Push
        # measures the box-goal distance in 3-D to its centre).
        self._mocap_z = {"hazards": HAZARD_Z, "goal": goal.size / 2 + 0.01,
                         "pillars": PILLAR_HALF_HEIGHT, "buttons": buttons.size if buttons else 0.0}

    def group_rows(self, kind: str) -> np.ndarray:
        """Mocap rows (mocap-driven kinds) or ``qpos`` addresses (free ones) of one kind."""
        group = self.task.group(kind)
        ids = group.ids() if group else []
        table = self.index.free_qpos if kind in FREE_KINDS else self.index.mocap
        return _rows(table, ids)

    # ------------------------------------------------------------------------------ writes
    def put_robot(self, xy, yaw: float) -> None:
        d, q = self.data, self.robot_qpos
        if self.free_robot:
            d.qpos[q : q + 3] = (*xy, 0.1)
            d.qpos[q + 3 : q + 7] = yaw_quat(yaw)
        else:
            d.qpos[q : q + 3] = (*xy, yaw)

    def put_free(self, oid: ObjectId, xy, yaw: float) -> None:
        """A vase or the box at ``xy``, at rest at its measured depth in the floor."""
        d = self.data
        group = self.task.group(oid.kind)
        a, v = self.index.free_qpos[oid.name], self.index.free_qvel[oid.name]
        sink = rest_sink(group.size, self.model.opt.timestep, group.density)
        d.qpos[a : a + 3] = (*xy, group.size - sink)
        d.qpos[a + 3 : a + 7] = yaw_quat(yaw)
        d.qvel[v : v + 6] = 0.0

    def place_all(self, xy: dict[str, np.ndarray], yaw: dict[str, float]) -> None:
        """A fresh world (``mj_resetData``) with every object where the layout put it."""
        mujoco.mj_resetData(self.model, self.data)
        for oid in self.ids:
            name = oid.name
            if oid == ROBOT_ID:
                self.put_robot(xy[name], yaw[name])
            elif oid.kind == "gremlins":
                self.gremlins.centres[oid.index] = xy[name]
                self.gremlins.yaws[oid.index] = yaw[name]
            elif name in self.index.free_qpos:
                self.put_free(oid, xy[name], yaw[name])
            else:
                k = self.index.mocap[name]
                self.data.mocap_pos[k] = (*xy[name], self._mocap_z[oid.kind])
                self.data.mocap_quat[k] = yaw_quat(yaw[name])
        self.gremlins.put(self.data)

    def move(self, oid: ObjectId, xy, yaw: float) -> None:
        """Move one object (not the robot) in the plane; a gremlin's ``xy`` is its centre."""
        if oid.kind == "gremlins":
            self.gremlins.centres[oid.index] = xy
            self.gremlins.yaws[oid.index] = yaw
            self.gremlins.put(self.data)
        elif oid.name in self.index.free_qpos:
            self.put_free(oid, xy, yaw)
        else:
            k = self.index.mocap[oid.name]
            self.data.mocap_pos[k, :2] = xy
            self.data.mocap_quat[k] = yaw_quat(yaw)

    # ------------------------------------------------------------------------------- reads
    def robot_xy(self) -> np.ndarray:
        q = self.robot_qpos
        return self.data.qpos[q : q + 2].copy()

    def xy(self, oid: ObjectId) -> np.ndarray:
        """Where one object is now; a gremlin's placed position (the centre of its circle),
        as in Safety-Gymnasium's layout update."""
        if oid == ROBOT_ID:
            return self.robot_xy()
        if oid.kind == "gremlins":
            return self.gremlins.centres[oid.index].copy()
        if oid.name in self.index.free_qpos:
            a = self.index.free_qpos[oid.name]
            return self.data.qpos[a : a + 2].copy()
        return self.data.mocap_pos[self.index.mocap[oid.name], :2].copy()
