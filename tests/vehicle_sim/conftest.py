"""Fixtures of the vehicle_sim tests (helpers in simkit.py, a name unique in tests/)."""

from __future__ import annotations

import pytest
from simkit import Sim, make_sim

from vehicle_sim.flavours import ARDUPILOT, PX4


@pytest.fixture
def px4() -> Sim:
    return make_sim(PX4)


@pytest.fixture
def ardu() -> Sim:
    return make_sim(ARDUPILOT)
