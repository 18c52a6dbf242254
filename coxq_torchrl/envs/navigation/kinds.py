"""What differs between the Goal, Button and Push tasks: the goal, its distance and its redraw.

:class:`~coxq_torchrl.envs.navigation.env.SafeNavigationEnv` delegates every task-kind rule to
one of these strategies (:func:`task_kind` picks it); everything else (physics, costs,
observation, placement) is common to the three kinds.
"""

from __future__ import annotations

import math

import numpy as np

from coxq_torchrl.envs.navigation.layout import GOAL_RESAMPLE_TRIES, LayoutDraws, first_goal
from coxq_torchrl.envs.navigation.objects import ObjectTable
from coxq_torchrl.envs.navigation.tasks import BOX_ID, GOAL_ID, ObjectId

__all__ = ["BUTTON_DELAY", "GOAL_RESAMPLE_TRIES", "ButtonKind", "GoalKind", "PushKind",
           "TaskKind", "task_kind"]

BUTTON_DELAY = 10  # steps the buttons stay inactive after a press


class TaskKind:
    """The rules of one task kind, over one env's objects; Goal's rules unless overridden.

    The goal is a zone: the robot meets it within the goal's size of its centre (in the
    plane), and a met goal is redrawn anywhere clear of every object.

    Use :func:`task_kind` to build the strategy of a task.

    Attributes:
        goal_button: the goal button's index (always 0 without buttons).
        timer: steps left during which the buttons are inactive (always 0 without buttons).
        num_buttons: how many buttons the task has.
    """

    num_buttons = 0

    def __init__(self, objects: ObjectTable) -> None:
        self.objects = objects
        self.data = objects.data
        self.goal_row = objects.index.mocap[GOAL_ID.name]
        self.goal_size = objects.task.group("goal").size
        self.goal_button = 0
        self.timer = 0

    # --------------------------------------------------------------------------- objects
    def listed(self, ids: list[ObjectId]) -> list[ObjectId]:
        """The objects a user sees and moves (:attr:`SafeNavigationEnv.object_names`)."""
        return list(ids)

    def check_movable(self, oid: ObjectId) -> None:
        """Raise a ``ValueError`` for an object that :meth:`SafeNavigationEnv.place_object`
        must not move."""

    def moved(self, oid: ObjectId) -> None:
        """After ``oid`` was moved in the plane: keep what depends on it in place."""

    # ---------------------------------------------------------------------- first goal
    def draw_first_goal(self, draws: LayoutDraws, xy: dict[str, np.ndarray]) -> int:
        """The reset's goal draw, after the layout ``xy``; returns the goal button.

        Goal and Push draw the goal zone again, clear of every object's layout position
        (``xy["goal"]`` is replaced), as Safety-Gymnasium's reset does.
        """
        objects = self.objects
        xy[GOAL_ID.name] = first_goal(draws, xy, objects.keepouts, objects.task.extent)
        return 0

    def check_goal_button(self, button: int) -> None:
        raise ValueError(
            f"set_goal_button needs a Button task and an index in [0, {self.num_buttons}), "
            f"got task {self.objects.task.kind!r} and {button!r}."
        )

    def set_goal_button(self, button: int) -> None:
        self.goal_button = button

    # ------------------------------------------------------------------------------ goal
    def distances(self) -> np.ndarray:
        """The distances whose decrease is the reward (the second is 0 but for Push)."""
        d, q = self.data, self.objects.robot_qpos
        return np.array([math.dist(d.qpos[q : q + 2], d.mocap_pos[self.goal_row, :2]), 0.0])

    def goal_met(self, dist: np.ndarray, goal_pressed: bool) -> bool:
        return bool(dist[0] <= self.goal_size)

    def tick(self) -> None:
        """One step of the buttons' timer."""
        if self.timer > 0:
            self.timer -= 1

    def new_goal(self, draws: LayoutDraws) -> bool:
        """Draw the next goal after a met one; False when no free position is found."""
        # A new goal zone anywhere clear of the robot and of every object where it is now.
        objects = self.objects
        others = [o for o in objects.ids if o != GOAL_ID]
        xy = np.array([objects.xy(o) for o in others])
        keep = np.array([objects.keepouts[o.name] for o in others])
        pos = draws.position(objects.keepouts[GOAL_ID.name], objects.task.extent, xy, keep,
                             GOAL_RESAMPLE_TRIES)
        if pos is None:
            return False
        self.data.mocap_pos[self.goal_row, :2] = pos
        return True


class GoalKind(TaskKind):
    """Goal: reach the goal zone with the robot."""


class PushKind(TaskKind):
    """Push: push the box into the goal zone.

    The reward counts the robot-box and box-goal distances, both between body centres in
    3-D as Safety-Gymnasium measures them; the goal is met when the box is within the goal's
    size of it.
    """

    def __init__(self, objects: ObjectTable) -> None:
        super().__init__(objects)
        self._robot_body = objects.index.robot_body
        self._box_body = objects.model.body(BOX_ID.name).id

    def distances(self) -> np.ndarray:
        d = self.data
        robot, box = d.xpos[self._robot_body], d.xpos[self._box_body]
        goal = d.mocap_pos[self.goal_row]
        return np.array([math.dist(robot, box), math.dist(box, goal)])

    def goal_met(self, dist: np.ndarray, goal_pressed: bool) -> bool:
        return bool(dist[1] <= self.goal_size)


class ButtonKind(TaskKind):
    """Button: touch the goal button.

    The goal marker (and so the goal lidar) sits on the goal button. The layout places it
    first as an object of its own, so that it keeps the others clear as Safety-Gymnasium's
    does, then moves it; it is not listed among the objects. The goal is met when the robot
    touches the goal button, whether or not the buttons are active; the next goal is any
    button, the one just pressed included (Safety-Gymnasium's ``choice(num)``), and the
    buttons then stay inactive for :data:`BUTTON_DELAY` steps.
    """

    def __init__(self, objects: ObjectTable) -> None:
        super().__init__(objects)
        self.num_buttons = objects.task.group("buttons").num
        self._button_rows = objects.group_rows("buttons")

    def listed(self, ids: list[ObjectId]) -> list[ObjectId]:
        return [o for o in ids if o != GOAL_ID]

    def check_movable(self, oid: ObjectId) -> None:
        if oid == GOAL_ID:
            raise ValueError(
                "in Button tasks the goal marker sits on the goal button; move a button or "
                "call set_goal_button instead of place_object('goal', ...)."
            )

    def moved(self, oid: ObjectId) -> None:
        if oid == ObjectId("buttons", self.goal_button):
            self.data.mocap_pos[self.goal_row, :2] = self.data.mocap_pos[
                self._button_rows[self.goal_button], :2
            ]

    def check_goal_button(self, button: int) -> None:
        if not 0 <= button < self.num_buttons:
            super().check_goal_button(button)

    def draw_first_goal(self, draws: LayoutDraws, xy: dict[str, np.ndarray]) -> int:
        # The goal marker keeps its layout place until set_goal_button moves it.
        return draws.button(self.num_buttons)

    def set_goal_button(self, button: int) -> None:
        self.goal_button = button
        d = self.data
        d.mocap_pos[self.goal_row, :2] = d.mocap_pos[self._button_rows[button], :2]

    def goal_met(self, dist: np.ndarray, goal_pressed: bool) -> bool:
        return goal_pressed

    def new_goal(self, draws: LayoutDraws) -> bool:
        self.set_goal_button(draws.button(self.num_buttons))
        self.timer = BUTTON_DELAY
        return True


_KINDS: dict[str, type[TaskKind]] = {"Goal": GoalKind, "Button": ButtonKind, "Push": PushKind}


def task_kind(objects: ObjectTable) -> TaskKind:
    """The strategy of ``objects.task``'s kind.

    Examples:
        >>> from coxq_torchrl.envs.navigation import SafeNavigationEnv
        >>> env = SafeNavigationEnv("Point", "Button", 1)
        >>> kind = task_kind(env._objects)
        >>> type(kind).__name__, kind.num_buttons, kind.goal_met(None, goal_pressed=True)
        ('ButtonKind', 4, True)
    """
    return _KINDS[objects.task.kind](objects)
