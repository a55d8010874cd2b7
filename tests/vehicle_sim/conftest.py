"""Fixtures of the vehicle_sim tests (their helpers: support/simkit.py)."""

from __future__ import annotations

import pytest
from support.simkit import Sim, make_sim

from vehicle_sim.flavours import ARDUPILOT, PX4


@pytest.fixture
def px4() -> Sim:
    return make_sim(PX4)


@pytest.fixture
def ardu() -> Sim:
    return make_sim(ARDUPILOT)
