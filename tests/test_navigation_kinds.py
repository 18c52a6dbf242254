"""The navigation env's parts: task-kind strategies, contact terms, object ids."""

import numpy as np
import pytest

from coxq_torchrl.envs.navigation import SafeNavigationEnv
from coxq_torchrl.envs.navigation.costs import ContactTerm
from coxq_torchrl.envs.navigation.kinds import ButtonKind, GoalKind, PushKind
from coxq_torchrl.envs.navigation.tasks import ObjectId


@pytest.mark.parametrize(("task", "strategy"),
                         [("Goal", GoalKind), ("Button", ButtonKind), ("Push", PushKind)])
def test_each_task_kind_has_its_strategy(task, strategy):
    assert type(SafeNavigationEnv("Point", task, 1)._kind) is strategy


def test_object_ids_name_the_model_objects():
    env = SafeNavigationEnv("Car", "Button", 2)
    ids = env._objects.ids
    assert ids[0] == ObjectId("robot") and ObjectId("gremlins", 5) in ids
    assert [o.name for o in ids if o.kind == "buttons"] == [f"buttons{i}" for i in range(4)]
    # Every object's geoms carry its (kind, index): contacts need no name parsing.
    for oid in ids[1:]:
        geoms = env.model.geom_bodyid == env.model.body(oid.name).id
        assert set(env.index.geom_kind[geoms]) == {oid.kind}
        assert set(env.index.geom_object[geoms]) == {-1 if oid.kind == "goal" else oid.index}


def test_contact_terms_index_the_costly_kinds():
    assert [t.kind for t in ContactTerm][1:] == ["vases", "gremlins", "buttons", "pillars"]
    env = SafeNavigationEnv("Point", "Push", 2)  # costly pillars, no costly vases
    term = env._costs._contact_term
    pillar = env.model.geom_bodyid == env.model.body("pillars0").id
    assert set(term[pillar]) == {ContactTerm.PILLARS}
    assert set(term[~np.isin(env.index.geom_kind, ["pillars"])]) == {ContactTerm.NONE}


def test_object_xy_rejects_an_unknown_kind():
    env = SafeNavigationEnv("Point", "Goal", 1)
    env.reset(seed=0)
    assert env.object_xy("pillars").shape == (0, 2)  # a known kind this task lacks
    with pytest.raises(ValueError, match=r"kind must be one of \('goal', .*got 'hazard'"):
        env.object_xy("hazard")
