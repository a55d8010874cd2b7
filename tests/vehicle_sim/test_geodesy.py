"""The fast scalar geodesy agrees with planner.geo (the project's one reference)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from planner import GeoOrigin, geodetic_to_mission, mission_to_geodetic
from planner.geo import LocalFrame


@given(
    lat0=st.floats(-80, 80), lon0=st.floats(-179, 179), alt0=st.floats(-100, 3000),
    x=st.floats(-20e3, 20e3), y=st.floats(-20e3, 20e3), z=st.floats(-100, 5000),
)  # fmt: skip
def test_matches_planner_geo_to_a_millimetre(
    *, lat0: float, lon0: float, alt0: float, x: float, y: float, z: float
) -> None:
    origin = GeoOrigin(lat0, lon0, alt0)
    frame = LocalFrame(origin)
    lat, lon, alt = frame.to_geodetic(x, y, z)
    ref_lat, ref_lon, ref_alt = mission_to_geodetic(x, y, z, origin)
    assert abs(lat - float(ref_lat)) < 1e-8
    assert abs(lon - float(ref_lon)) < 1e-8
    assert abs(alt - float(ref_alt)) < 1e-9
    bx, by, bz = frame.to_mission(lat, lon, alt)
    rx, ry, _rz = geodetic_to_mission(lat, lon, alt, origin)
    assert abs(bx - float(rx)) < 1e-3
    assert abs(by - float(ry)) < 1e-3
    assert abs(bx - x) < 1e-3
    assert abs(by - y) < 1e-3
    assert abs(bz - z) < 1e-9
