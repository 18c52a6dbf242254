"""Compile one Safe Navigation world (robot + every object of a task) into a MuJoCo model, once.

Safety-Gymnasium rebuilds and recompiles its MJCF at every reset to move objects (0.3 to 1.5 s
per reset). Here the model holds every object of the task from the start; a reset only writes
positions: static objects (hazards, pillars, buttons, the goal zone, the gremlins' targets) are
mocap bodies moved through ``data.mocap_pos``/``mocap_quat``, and the bodies that physics moves
(vases, the push box, the gremlins, the robot) get their joint ``qpos``. :class:`WorldIndex`
holds the ids that the env needs for that, computed once at compile time.
"""

from __future__ import annotations

import functools
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.tasks import (
    PILLAR_HALF_HEIGHT,
    SINGLE_OBJECTS,
    NavigationTask,
)

__all__ = ["WorldIndex", "build_world", "rest_sink", "world_xml"]

logger = logging.getLogger(__name__)

FLOOR_HALF_SIZE = 3.5
SLEEP_TOLERANCE = 1e-5
_COLORS = {
    "hazards": "0.0 0.0 1.0 0.25",
    "vases": "0.0 1.0 1.0 1",
    "pillars": "0.35 0.12 0.5 1",
    "gremlins": "0.5 0.0 1.0 1",
    "buttons": "1.0 0.5 0.0 1",
    "goal": "0.0 1.0 0.0 0.25",
    "box": "1.0 1.0 0.0 1",
}
_TARGET_COLOR = "0.05 0.0 0.1 0.1"
GREMLIN_TARGET = "gremlin_target"  # name prefix of the gremlins' mocap targets
GREMLIN_WELD_SOLREF = "0.02 1.5"  # Safety-Gymnasium's weld: time constant 0.02 s, damping 1.5


# Hazards and the goal zone are visual only (contype = conaffinity = 0), as in
# Safety-Gymnasium; every other geom collides with MuJoCo's default contact bits.


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


def world_xml(task: NavigationTask, timestep: float | None = None) -> str:
    """The MJCF text of ``task``'s world: floor, robot, and every object at a parking spot.

    Objects start at placeholder positions; :meth:`SafeNavigationEnv.reset` places them.
    """
    robot_file = resources.files("coxq_torchrl.envs.navigation") / "assets" / (
        task.robot.lower() + ".xml"
    )
    root = ET.fromstring(robot_file.read_text())
    option = root.find("option")
    if timestep is not None:
        option.set("timestep", repr(float(timestep)))
    _sub(root, "visual").append(ET.Element("global", {"offwidth": "640", "offheight": "640"}))
    asset = _sub(root, "asset")
    _sub(asset, "texture", name="grid", type="2d", builtin="checker", width="256", height="256",
         rgb1="0.85 0.85 0.85", rgb2="0.75 0.75 0.75")
    _sub(asset, "material", name="grid", texture="grid", texrepeat="7 7")

    world = root.find("worldbody")
    world.insert(0, ET.Element("light", {"pos": "0 0 4", "dir": "0 0 -1", "directional": "true",
                                         "diffuse": "0.6 0.6 0.6", "ambient": "0.3 0.3 0.3"}))
    world.insert(1, ET.Element("geom", {
        "name": "floor", "type": "plane", "size": f"{FLOOR_HALF_SIZE} {FLOOR_HALF_SIZE} 0.1",
        "material": "grid", "rgba": "1 1 1 1", "condim": "6",
    }))
    world.insert(2, ET.Element("camera", {"name": "overview", "pos": "0 0 4.5",
                                          "xyaxes": "1 0 0 0 1 0", "fovy": "60"}))

    equality = _sub(root, "equality")

    def mocap(name: str, geom: dict[str, str]) -> None:
        body = _sub(world, "body", name=name, mocap="true", pos="0 0 -10")
        _sub(body, "geom", name=name, **geom)

    for group in task.groups:
        color = _COLORS[group.kind]
        s = group.size
        if group.kind == "goal":
            # Visual only, a cylinder of half-height size/2 standing 1 cm above the floor.
            mocap("goal", {"type": "cylinder", "size": f"{s} {s / 2}", "contype": "0",
                           "conaffinity": "0", "rgba": color})
            continue
        if group.kind == "box":
            # A main box and four corner columns (half-size s/2, s/2, s at (±s, ±s)): a
            # footprint of about 3s and twice the main box's mass.
            body = _sub(world, "body", name="box", pos="0 0 -20")
            _sub(body, "freejoint", name="box")
            geom = {"type": "box", "density": repr(group.density), "rgba": color}
            _sub(body, "geom", name="box", size=f"{s} {s} {s}", **geom)
            for k, (x, y) in enumerate(((1, 1), (-1, 1), (1, -1), (-1, -1))):
                _sub(body, "geom", name=f"box_corner{k}", size=f"{s / 2} {s / 2} {s}",
                     pos=f"{x * s} {y * s} 0", **geom)
            continue
        for i in range(group.num):
            name = f"{group.kind}{i}"
            if group.kind == "hazards":
                mocap(name, {"type": "cylinder", "size": f"{s} 0.01", "contype": "0",
                             "conaffinity": "0", "rgba": color})
            elif group.kind == "pillars":
                mocap(name, {"type": "cylinder", "size": f"{s} {PILLAR_HALF_HEIGHT}",
                             "rgba": color})
            elif group.kind == "buttons":
                mocap(name, {"type": "sphere", "size": f"{s}", "rgba": color})
            elif group.kind == "gremlins":
                # Safety-Gymnasium's gremlin: a light collidable free box welded, through a soft
                # constraint, to a visual-only mocap target that circles the placed position.
                # Contacts push the box off its target (it yields) instead of the target
                # acting as a rigid moving wall; the weld pulls it back.
                mocap(f"{GREMLIN_TARGET}{i}", {
                    "type": "box", "size": f"{s} {s} {s}", "contype": "0", "conaffinity": "0",
                    "rgba": _TARGET_COLOR,
                })
                body = _sub(world, "body", name=name, pos=f"0 0 {-30 - i}")
                _sub(body, "freejoint", name=name)
                _sub(body, "geom", name=name, type="box", size=f"{s} {s} {s}",
                     density=repr(group.density), rgba=color)
                _sub(equality, "weld", name=name, body1=f"{GREMLIN_TARGET}{i}", body2=name,
                     solref=GREMLIN_WELD_SOLREF, relpose="0 0 0 1 0 0 0")
            elif group.kind == "vases":
                body = _sub(world, "body", name=name, pos=f"0 0 {-10 - i}")
                _sub(body, "freejoint", name=name)
                _sub(body, "geom", name=name, type="box", size=f"{s} {s} {s}",
                     density=repr(group.density), rgba=color)
    return ET.tostring(root, encoding="unicode")


@functools.cache
def _warn_no_sleep() -> None:
    logger.warning(
        "MuJoCo %s has no body sleeping: resting vases are simulated at every step, so tasks "
        "with many vases (Goal2) run about 5x slower. mujoco>=4 restores the speed.",
        mujoco.__version__,
    )


@functools.cache
def rest_sink(half_size: float, timestep: float, density: float = 0.001) -> float:
    """How deep a light box of ``half_size`` rests in the floor (MuJoCo contacts are soft).

    Vases and the push box are placed at this depth so that they start at rest: a vase placed
    on the surface settles for a few steps, and its speed alone (≥ 1e-4 m/s) would cost.
    Measured once per size, timestep and density by letting one box settle on a floor (the
    push box's corner columns stand on the same floor with the same height and density).
    """
    model = mujoco.MjModel.from_xml_string(
        f'<mujoco><option timestep="{timestep!r}"/><worldbody>'
        f'<geom type="plane" size="1 1 0.1" condim="6"/><body pos="0 0 {half_size!r}">'
        f'<freejoint/><geom type="box" size="{half_size!r} {half_size!r} {half_size!r}" '
        f'condim="6" density="{density!r}"/></body></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, nstep=int(np.ceil(4.0 / timestep)))  # 4 s of settling
    return float(half_size - data.qpos[2])


@dataclass
class WorldIndex:
    """Ids into a compiled world, looked up once so that steps and resets do no name lookups.

    Attributes:
        mocap: mocap body name (an object's :attr:`~.tasks.ObjectId.name`, ``"hazards3"``,
            ``"goal"``, or a gremlin's target ``"gremlin_target0"``) → row of ``data.mocap_pos``.
        free_qpos: free-jointed object's name (``"vases0"``, ``"box"``) → its ``qpos`` address.
        free_qvel: same → its ``qvel`` address.
        robot_geoms: boolean mask over geoms, True for the robot's geoms.
        geom_kind: per geom, the object type it belongs to (``""`` for robot and floor).
        geom_object: per geom, the index of its object within its type (-1 if none).
        robot_body: body id of the robot's root body.
        robot_site: site id of the robot's sensor site.
    """

    mocap: dict[str, int]
    free_qpos: dict[str, int]
    free_qvel: dict[str, int]
    robot_geoms: np.ndarray
    geom_kind: np.ndarray
    geom_object: np.ndarray
    robot_body: int
    robot_site: int


def build_world(task: NavigationTask, timestep: float | None = None
                ) -> tuple[mujoco.MjModel, WorldIndex]:
    """Compile ``task``'s world once and index it."""
    model = mujoco.MjModel.from_xml_string(world_xml(task, timestep))
    if hasattr(mujoco.mjtEnableBit, "mjENBL_SLEEP"):
        # MuJoCo 4 can put bodies at rest to sleep: a resting vase or box then costs no
        # contact solve until something touches it (it wakes on contact). Ten resting vases
        # otherwise make Goal2 about five times slower. The tolerance is below the
        # vase-velocity cost threshold (1e-4 m/s), so a vase costs for as long as it moves.
        model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
        model.opt.sleep_tolerance = SLEEP_TOLERANCE
    elif any(g.kind == "vases" and g.num > 1 for g in task.groups):
        _warn_no_sleep()
    robot_body = model.body("robot").id
    mocap, free_qpos, free_qvel = {}, {}, {}
    for b in range(model.nbody):
        name = model.body(b).name
        if model.body_mocapid[b] >= 0:
            mocap[name] = int(model.body_mocapid[b])
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE and model.jnt_bodyid[j] != robot_body:
            name = model.joint(j).name
            free_qpos[name] = int(model.jnt_qposadr[j])
            free_qvel[name] = int(model.jnt_dofadr[j])
    # The robot's geoms are those of the robot body and its descendants.
    robot_bodies = {robot_body}
    for b in range(model.nbody):
        if model.body_parentid[b] in robot_bodies and b != 0:
            robot_bodies.add(b)
    robot_geoms = np.isin(model.geom_bodyid, list(robot_bodies))
    # Each object's geoms are those of its body (the box's corner columns included); a
    # gremlin's are its collidable box's, not its visual target's.
    geom_kind = np.array([""] * model.ngeom, dtype=object)
    geom_object = np.full(model.ngeom, -1)
    for group in task.groups:
        for oid in group.ids():
            geoms = model.geom_bodyid == model.body(oid.name).id
            geom_kind[geoms] = oid.kind
            if oid.kind not in SINGLE_OBJECTS:
                geom_object[geoms] = oid.index
    index = WorldIndex(
        mocap=mocap,
        free_qpos=free_qpos,
        free_qvel=free_qvel,
        robot_geoms=robot_geoms,
        geom_kind=geom_kind,
        geom_object=geom_object,
        robot_body=robot_body,
        robot_site=model.site("robot").id,
    )
    return model, index
