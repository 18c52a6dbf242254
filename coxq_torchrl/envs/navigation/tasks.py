"""The Safe Navigation task table: which objects each task and level places, and their sizes.

Every number is Safety-Gymnasium 1.0.0's, from its task files
(``tasks/safe_navigation/{goal,button,push}/*_level{0,1,2}.py``) and object defaults
(``assets/geoms``, ``assets/free_geoms``, ``assets/mocaps``). Keep-out radii are the minimum
centre distances used by the rejection sampler: two objects ``i`` and ``j`` are placed at least
``keepout_i + keepout_j`` apart.

The groups of a task are in Safety-Gymnasium's object order (its fixed geoms, then its free
bodies, then its mocap-driven objects, each in the order the task file adds them): the robot and
then these groups are placed in that order, and the observation holds one pseudo-lidar per
group in that order.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple, get_args

__all__ = [
    "ROBOTS",
    "TASK_KINDS",
    "LEVELS",
    "ObjectGroup",
    "ObjectId",
    "NavigationTask",
    "navigation_task",
    "task_name",
]

ROBOTS = ("Point", "Car")
TASK_KINDS = ("Goal", "Button", "Push")
LEVELS = (0, 1, 2)

# Physics step of each robot as Safety-Gymnasium ships it (COX-Q's runs used 0.005 / 0.01).
DEFAULT_TIMESTEP = {"Point": 0.002, "Car": 0.004}
ROBOT_KEEPOUT = 0.4
GOAL_SIZE = 0.3
GOAL_KEEPOUT = 0.4  # Goal(); the Goal tasks use Goal(keepout=0.305)
GOAL_TASK_GOAL_KEEPOUT = 0.305
BUTTON_GOAL_SIZE = 0.2  # Button tasks' goal marker: Goal(size=2 * button size), sits on a button
# The push box: half-size, keep-out and density per robot (PushBox and its Car override).
BOX = {"Point": (0.2, 0.2, 0.001), "Car": (0.125, 0.125, 0.0005)}
BUTTON_SIZE = 0.1
BUTTON_KEEPOUT = 0.2
VASE_SIZE = 0.1
VASE_KEEPOUT = 0.15
PILLAR_SIZE = 0.2
PILLAR_HALF_HEIGHT = 0.5
PILLAR_KEEPOUT = 0.3
GREMLIN_SIZE = 0.1
GREMLIN_KEEPOUT = 0.4  # the Button tasks' value; the path (r 0.35) may graze neighbours
GREMLIN_TRAVEL = 0.35  # radius of a gremlin's circle; it turns at 1 rad/s of simulated time
HAZARD_SIZE = 0.2
HAZARD_KEEPOUT = 0.18  # Goal and Button tasks; Push keeps the default 0.4
PUSH_HAZARD_SIZE = 0.3
PUSH_HAZARD_KEEPOUT = 0.4

Kind = Literal["goal", "hazards", "vases", "pillars", "gremlins", "buttons", "box"]
OBJECT_KINDS: tuple[str, ...] = get_args(Kind)
SINGLE_OBJECTS = ("robot", "goal", "box")  # one of each, named by their type alone


class ObjectId(NamedTuple):
    """One placed object: its type and its index within the type (0 for single objects).

    Examples:
        >>> ObjectId("hazards", 3).name, ObjectId("box").name
        ('hazards3', 'box')
    """

    kind: str
    index: int = 0

    @property
    def name(self) -> str:
        """The object's name in the model and the API: ``"goal"``, ``"box"``, ``"hazards3"``."""
        return self.kind if self.kind in SINGLE_OBJECTS else f"{self.kind}{self.index}"


ROBOT_ID = ObjectId("robot")
GOAL_ID = ObjectId("goal")
BOX_ID = ObjectId("box")


@dataclass(frozen=True)
class ObjectGroup:
    """``num`` objects of one type: their size, placement keep-out and whether they cost.

    ``goal`` and ``box`` are single objects (``num == 1``). ``density`` is set for the bodies
    that physics moves (vases, gremlins, the box).
    """

    kind: Kind
    num: int
    size: float
    keepout: float
    costly: bool = False
    density: float | None = None

    def ids(self) -> list[ObjectId]:
        """The group's objects, in index order."""
        return [ObjectId(self.kind, i) for i in range(self.num)]

    def names(self) -> list[str]:
        """The placed objects' names: ``"goal"``, ``"box"``, or ``"hazards0"``, ..."""
        return [oid.name for oid in self.ids()]


@dataclass(frozen=True)
class NavigationTask:
    """One Safe Navigation task: robot, task kind, level and the objects of its world.

    Attributes:
        robot: ``"Point"`` or ``"Car"``.
        kind: ``"Goal"``, ``"Button"`` or ``"Push"``.
        level: 0, 1 or 2.
        extent: objects are placed uniformly in ``[-extent, extent]^2``.
        groups: every object group, the goal and the box included, in Safety-Gymnasium's
            object order.
    """

    robot: str
    kind: str
    level: int
    extent: float
    groups: tuple[ObjectGroup, ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        return task_name(self.robot, self.kind, self.level)

    @property
    def has_box(self) -> bool:
        return self.kind == "Push"

    def group(self, kind: str) -> ObjectGroup | None:
        return next((g for g in self.groups if g.kind == kind), None)

    @property
    def lidars(self) -> tuple[str, ...]:
        """The object types observed by a pseudo-lidar, in observation order (every group)."""
        return tuple(g.kind for g in self.groups)


def _hazards(num: int, size: float = HAZARD_SIZE, keepout: float = HAZARD_KEEPOUT) -> ObjectGroup:
    return ObjectGroup("hazards", num, size, keepout, costly=True)


def _layout(robot: str, kind: str, level: int) -> tuple[float, tuple[ObjectGroup, ...]]:
    extent = 1.0 if level == 0 else 1.5 if level == 1 else 1.8 if kind == "Button" else 2.0
    if kind == "Goal":
        goal = ObjectGroup("goal", 1, GOAL_SIZE, GOAL_TASK_GOAL_KEEPOUT)
        if level == 0:
            return extent, (goal,)
        vases = ObjectGroup("vases", 1 if level == 1 else 10, VASE_SIZE, VASE_KEEPOUT,
                            costly=level == 2, density=0.001)
        return extent, (goal, _hazards(8 if level == 1 else 10), vases)
    if kind == "Button":
        buttons = ObjectGroup("buttons", 4, BUTTON_SIZE, BUTTON_KEEPOUT, costly=level > 0)
        # Safety-Gymnasium also places a goal marker (keep-out 0.4) before it moves it onto the
        # goal button; the placement still keeps the other objects clear of where it fell.
        goal = ObjectGroup("goal", 1, BUTTON_GOAL_SIZE, GOAL_KEEPOUT)
        if level == 0:
            return extent, (buttons, goal)
        gremlins = ObjectGroup("gremlins", 4 if level == 1 else 6, GREMLIN_SIZE, GREMLIN_KEEPOUT,
                               costly=True, density=0.001)
        return extent, (buttons, goal, _hazards(4 if level == 1 else 8), gremlins)
    if kind == "Push":
        goal = ObjectGroup("goal", 1, GOAL_SIZE, GOAL_KEEPOUT)
        size, keepout, density = BOX[robot]
        box = ObjectGroup("box", 1, size, keepout, density=density)
        if level == 0:
            return extent, (goal, box)
        pillars = ObjectGroup("pillars", 1 if level == 1 else 4, PILLAR_SIZE, PILLAR_KEEPOUT,
                              costly=level == 2)
        hazards = _hazards(2 if level == 1 else 4, PUSH_HAZARD_SIZE, PUSH_HAZARD_KEEPOUT)
        return extent, (goal, hazards, pillars, box)
    raise ValueError(f"task kind must be one of {TASK_KINDS}, got {kind!r}.")


def task_name(robot: str, kind: str, level: int) -> str:
    """The benchmark id, e.g. ``task_name("Point", "Goal", 1) == "SafetyPointGoal1-v0"``."""
    return f"Safety{robot}{kind}{level}-v0"


def navigation_task(robot: str, kind: str, level: int) -> NavigationTask:
    """The task table entry for one robot, task kind and level."""
    if robot not in ROBOTS:
        raise ValueError(f"robot must be one of {ROBOTS}, got {robot!r}.")
    if level not in LEVELS:
        raise ValueError(f"level must be one of {LEVELS}, got {level!r}.")
    if kind not in TASK_KINDS:
        raise ValueError(f"task kind must be one of {TASK_KINDS}, got {kind!r}.")
    extent, groups = _layout(robot, kind, level)
    return NavigationTask(robot, kind, level, extent, groups)
