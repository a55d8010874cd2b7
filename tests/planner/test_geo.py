"""Mission frame <-> geodetic round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from planner import GeoOrigin, geodetic_to_mission, mission_to_geodetic, origin_placing
from planner.geo import enu_to_ned, ned_to_enu


@given(
    st.floats(-80, 80),
    st.floats(-179, 179),
    st.floats(-5000, 5000),
    st.floats(-5000, 5000),
    st.floats(-100, 3000),
)
def test_round_trip(lat: float, lon: float, x: float, y: float, z: float) -> None:
    origin = GeoOrigin(lat, lon, 12.5)
    la, lo, alt = mission_to_geodetic(x, y, z, origin)
    x2, y2, z2 = geodetic_to_mission(la, lo, alt, origin)
    assert float(x2) == pytest.approx(x, abs=1e-4)
    assert float(y2) == pytest.approx(y, abs=1e-4)
    assert float(z2) == pytest.approx(z, abs=1e-9)
    assert float(alt) == pytest.approx(z + 12.5)


def test_one_kilometre_north_and_east() -> None:
    origin = GeoOrigin(45.0, 7.0)
    lat, lon, _ = mission_to_geodetic(np.array([0.0, 1000.0]), np.array([1000.0, 0.0]), 0.0, origin)
    assert float(lat[0]) - 45.0 == pytest.approx(1000 / 111_132, rel=0.01)
    assert float(lon[1]) - 7.0 == pytest.approx(1000 / (111_320 * np.cos(np.radians(45))), rel=0.01)


def test_ned_enu() -> None:
    assert enu_to_ned(1.0, 2.0, 3.0) == (2.0, 1.0, -3.0)
    assert ned_to_enu(*enu_to_ned(1.0, 2.0, 3.0)) == (1.0, 2.0, 3.0)


@pytest.mark.parametrize(("lat", "lon"), [(91.0, 0.0), (0.0, 181.0), (float("nan"), 0.0)])
def test_origin_validation(lat: float, lon: float) -> None:
    with pytest.raises(ValueError, match="_deg"):
        GeoOrigin(lat, lon)


@given(
    lat=st.floats(-80.0, 80.0),
    lon=st.floats(-179.0, 179.0),
    x=st.floats(-5_000.0, 5_000.0),
    y=st.floats(-5_000.0, 5_000.0),
)
def test_origin_placing_puts_the_point_where_asked(
    lat: float, lon: float, x: float, y: float
) -> None:
    origin = origin_placing(lat, lon, (x, y), alt_m=12.5)
    px, py, pz = geodetic_to_mission(lat, lon, 100.0, origin)
    assert math.hypot(float(px) - x, float(py) - y) < 1e-4
    assert float(pz) == pytest.approx(87.5)
