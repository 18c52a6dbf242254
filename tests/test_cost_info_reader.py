"""CostInfoReader: the strict cost entry, and the event flags the driving tasks read with it."""

import pytest
import torch
from tensordict import TensorDict

from coxq_torchrl.envs import CostInfoReader
from coxq_torchrl.envs.driving.env import EVENT_FLAGS

INFO = {"cost": 10.0, "collision": True, "off_road": False, "off_route": False,
        "wrong_way": False, "reached_goal": False, "timeout": False}


def test_flags_are_read_as_bool_shaped_like_done():
    reader = CostInfoReader(flags=EVENT_FLAGS)
    td = reader(INFO, TensorDict())
    assert td["cost"].dtype == torch.float64 and td["cost"].shape == ()
    assert td["cost"].item() == 10.0
    for flag in EVENT_FLAGS:
        assert td[flag].dtype == torch.bool and td[flag].shape == (1,)
        assert td[flag].item() == INFO[flag]
    spec = reader.info_spec
    assert set(spec.keys()) == {"cost", *EVENT_FLAGS}
    assert spec["collision"].shape == (1,) and spec["collision"].dtype == torch.bool
    assert spec["cost"].shape == () and spec["cost"].dtype == torch.float64


def test_without_flags_only_the_cost_is_read():
    td = CostInfoReader()(INFO, TensorDict())
    assert set(td.keys()) == {"cost"}
    assert set(CostInfoReader().info_spec.keys()) == {"cost"}


def test_a_missing_flag_is_an_error_not_false():
    info = {k: v for k, v in INFO.items() if k != "off_road"}
    with pytest.raises(KeyError, match=r"event flag\(s\) \['off_road'\] missing"):
        CostInfoReader(flags=EVENT_FLAGS)(info, TensorDict())


def test_a_missing_cost_is_reported_before_the_flags():
    info = {k: v for k, v in INFO.items() if k not in ("cost", "collision")}
    with pytest.raises(KeyError, match=r"cost signal 'cost' not found"):
        CostInfoReader(flags=EVENT_FLAGS)(info, TensorDict())


@pytest.mark.parametrize(
    ("flags", "match"),
    [
        ("collision", r"flags must be a sequence of info keys \(str\), got 'collision'"),
        ((1, 2), r"flags must be a sequence of info keys \(str\), got \(1, 2\)"),
        (("cost",), r"flags must not include the cost key 'cost'"),
    ],
)
def test_bad_flags_are_clear_errors(flags, match):
    with pytest.raises(ValueError, match=match):
        CostInfoReader(flags=flags)
