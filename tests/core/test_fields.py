"""Every parameter block read from JSON refuses a non-object and unknown keys, naming itself."""

from __future__ import annotations

import pytest

from rt_engine.core.control.laws import LawParams
from rt_engine.core.model.actuator import ActuatorParams
from rt_engine.core.model.damper import BoucWenParams
from rt_engine.core.params import Realism

BLOCKS = [(LawParams, "law"), (Realism, "realism"), (BoucWenParams, "damper"), (ActuatorParams, "actuator")]


@pytest.mark.parametrize("cls, name", BLOCKS, ids=[n for _, n in BLOCKS])
def test_round_trip_and_refusals(cls, name):
    default = cls()
    assert cls.from_dict(default.to_dict()) == default
    with pytest.raises(ValueError, match=rf"^{name}: must be an object"):
        cls.from_dict([1, 2])
    with pytest.raises(ValueError, match=rf"^{name}: unknown field\(s\) \['warp'\]"):
        cls.from_dict({"warp": 9})
