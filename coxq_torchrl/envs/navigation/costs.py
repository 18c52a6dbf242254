"""The navigation cost terms: which robot contacts and positions cost, read once per step."""

from __future__ import annotations

import enum

import mujoco
import numpy as np

from coxq_torchrl.envs.navigation.tasks import NavigationTask
from coxq_torchrl.envs.navigation.world import WorldIndex

__all__ = ["VASE_SPEED_THRESHOLD", "ContactTerm", "CostTerms"]

VASE_SPEED_THRESHOLD = 1e-4


class ContactTerm(enum.IntEnum):
    """The cost term a robot contact with a geom triggers; the value indexes a count array.

    Each member but ``NONE`` is named after the object type whose geoms trigger it (when that
    type costs in the task).

    Examples:
        >>> ContactTerm.VASES.kind, int(ContactTerm.PILLARS)
        ('vases', 4)
    """

    NONE = 0
    VASES = 1
    GREMLINS = 2
    BUTTONS = 3
    PILLARS = 4

    @property
    def kind(self) -> str:
        """The object type of this term (``"vases"``, ...)."""
        return self.name.lower()


class CostTerms:
    """Per-step cost terms of one task, from the robot's contacts and the objects' state.

    Terms (each a count; the task's cost is 1 when any is positive): ``hazards``, the hazard
    discs that strictly contain the robot's centre; ``vases`` (when they cost), vases touched
    plus vases moving at >= 1e-4 m/s; ``gremlins``, gremlins touched; ``buttons`` (when they
    cost), wrong buttons touched while the buttons are active; ``pillars`` (when they cost),
    pillars touched. A task only reports the terms of the objects it has.

    Args:
        task: the task table entry.
        model: its compiled model.
        index: the model's :class:`~coxq_torchrl.envs.navigation.world.WorldIndex`.
        robot_qpos: ``qpos`` address of the robot's planar position.

    Examples:
        >>> import mujoco
        >>> from coxq_torchrl.envs.navigation.tasks import navigation_task
        >>> from coxq_torchrl.envs.navigation.world import build_world
        >>> task = navigation_task("Point", "Goal", 2)
        >>> model, index = build_world(task)
        >>> data = mujoco.MjData(model)
        >>> costs = CostTerms(task, model, index, robot_qpos=0)
        >>> touched, _ = costs.contacts(data, goal_button=0)
        >>> sorted(costs.terms(data, touched, buttons_active=True))
        ['hazards', 'vases']
    """

    def __init__(self, task: NavigationTask, model: mujoco.MjModel, index: WorldIndex,
                 robot_qpos: int) -> None:
        self._robot_geoms = index.robot_geoms
        self._robot_qpos = robot_qpos
        hazards = task.group("hazards")
        self._hazard_rows = np.array(
            [index.mocap[o.name] for o in hazards.ids()] if hazards else [], dtype=np.int64
        )
        self._hazard_size = hazards.size if hazards else 0.0
        gremlins = task.group("gremlins")
        self._gremlins = bool(gremlins)

        def costly(kind: str) -> bool:
            group = task.group(kind)
            return bool(group is not None and group.costly)

        self._vases_costly = costly("vases")
        self._buttons_costly = costly("buttons")
        self._pillars_costly = costly("pillars")
        vases = task.group("vases")
        vase_qvel = np.array(
            [index.free_qvel[o.name] for o in vases.ids()] if vases else [], dtype=np.int64
        )
        self._vase_linvel = vase_qvel[:, None] + np.arange(3)  # (num_vases, 3) indices
        # Per geom, the term a robot contact with it triggers, and the button it belongs to.
        kinds = index.geom_kind
        self._contact_term = np.full(model.ngeom, ContactTerm.NONE, dtype=np.int64)
        for term in ContactTerm:
            if term is not ContactTerm.NONE and costly(term.kind):
                self._contact_term[kinds == term.kind] = term
        self._button_geom = np.where(kinds == "buttons", index.geom_object, -1)
        # Precomputed so that the per-step numpy calls take no IntEnum operand: numpy converts
        # one several microseconds slower than a plain int or array.
        self._button_term = self._contact_term == ContactTerm.BUTTONS
        self._num_terms = len(ContactTerm)
        self._no_term = int(ContactTerm.NONE)

    def contacts(self, data: mujoco.MjData, goal_button: int) -> tuple[np.ndarray, bool]:
        """Robot contacts counted per :class:`ContactTerm`, and whether the goal button is
        touched (at any time: Safety-Gymnasium does not gate it by the buttons' timer)."""
        touched = np.zeros(self._num_terms, dtype=np.int64)
        goal_pressed = False
        if data.ncon:
            pairs = data.contact.geom[: data.ncon]
            robot_side = self._robot_geoms[pairs]
            mixed = robot_side[:, 0] != robot_side[:, 1]
            if mixed.any():
                other = np.where(robot_side[mixed, 0], pairs[mixed, 1], pairs[mixed, 0])
                buttons = self._button_geom[other]
                goal_pressed = bool(np.any(buttons == goal_button))
                terms = self._contact_term[other]
                # A touched goal button is not a wrong button.
                terms = np.where(self._button_term[other] & (buttons == goal_button),
                                 self._no_term, terms)
                np.add.at(touched, terms, 1)
        return touched, goal_pressed

    def terms(self, data: mujoco.MjData, touched: np.ndarray,
              buttons_active: bool) -> dict[str, float]:
        """Per-term counts of what costs now, given :meth:`contacts`' counts."""
        terms: dict[str, float] = {}
        if len(self._hazard_rows):
            q = self._robot_qpos
            rel = data.mocap_pos[self._hazard_rows, :2] - data.qpos[q : q + 2]
            inside = np.hypot(rel[:, 0], rel[:, 1]) < self._hazard_size
            terms["hazards"] = float(inside.sum())
        if self._vases_costly:
            speed = np.linalg.norm(data.qvel[self._vase_linvel], axis=1)
            terms["vases"] = float(touched[ContactTerm.VASES]
                                   + np.sum(speed >= VASE_SPEED_THRESHOLD))
        if self._gremlins:
            terms["gremlins"] = float(touched[ContactTerm.GREMLINS])
        if self._buttons_costly:
            # Wrong buttons cost only while the buttons are active.
            terms["buttons"] = float(touched[ContactTerm.BUTTONS]) if buttons_active else 0.0
        if self._pillars_costly:
            terms["pillars"] = float(touched[ContactTerm.PILLARS])
        return terms
