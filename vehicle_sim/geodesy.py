"""Fast scalar mission-frame <-> geodetic conversion for per-message use.

It computes exactly what :func:`planner.geo.mission_to_geodetic` and
:func:`planner.geo.geodetic_to_mission` compute (WGS84 ENU tangent plane at the origin,
heights kept absolute), but on plain floats: pymap3d's array path costs tens of
microseconds a call, far too much for 10 Hz telemetry of hundreds of vehicles. A test
checks the two agree to a millimetre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from planner import GeoOrigin

_A_M = 6378137.0  # WGS84 semi-major axis
_F = 1.0 / 298.257223563
_E2 = _F * (2.0 - _F)


@dataclass(frozen=True, slots=True)
class LocalFrame:
    """The mission frame (x east, y north, z = AMSL - origin.alt_m) anchored at ``origin``."""

    origin: GeoOrigin
    _trig: tuple[float, float, float, float] = field(init=False, repr=False)
    _ecef0: tuple[float, float, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        lat0 = math.radians(self.origin.lat_deg)
        lon0 = math.radians(self.origin.lon_deg)
        trig = (math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0))
        object.__setattr__(self, "_trig", trig)
        object.__setattr__(self, "_ecef0", _ecef(lat0, lon0))

    def to_geodetic(self, x_m: float, y_m: float, z_m: float) -> tuple[float, float, float]:
        """Mission frame -> (lat_deg, lon_deg, alt_amsl_m)."""
        slat, clat, slon, clon = self._trig
        t = -slat * y_m
        w = clat * y_m
        u = clon * t - slon * x_m
        v = slon * t + clon * x_m
        x0, y0, z0 = self._ecef0
        ex, ey, ez = x0 + u, y0 + v, z0 + w
        lon = math.atan2(ey, ex)
        p = math.hypot(ex, ey)
        lat = math.atan2(ez, p * (1.0 - _E2))
        for _ in range(4):  # converges to well under a micrometre at these heights
            s = math.sin(lat)
            n = _A_M / math.sqrt(1.0 - _E2 * s * s)
            h = p / math.cos(lat) - n
            lat = math.atan2(ez, p * (1.0 - _E2 * n / (n + h)))
        return math.degrees(lat), math.degrees(lon), z_m + self.origin.alt_m

    def to_mission(
        self, lat_deg: float, lon_deg: float, alt_amsl_m: float
    ) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) -> mission frame (x east, y north, z)."""
        slat, clat, slon, clon = self._trig
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        x0, y0, z0 = self._ecef0
        # as planner.geo: the point whose ENU "up" is 0 (on the tangent plane), so that
        # to_mission(to_geodetic(p)) == p
        h = 0.0
        for _ in range(3):
            ex, ey, ez = _ecef(lat, lon, h)
            dx, dy, dz = ex - x0, ey - y0, ez - z0
            t = clon * dx + slon * dy
            h -= clat * t + slat * dz
        ex, ey, ez = _ecef(lat, lon, h)
        dx, dy, dz = ex - x0, ey - y0, ez - z0
        t = clon * dx + slon * dy
        east = -slon * dx + clon * dy
        north = -slat * t + clat * dz
        return east, north, alt_amsl_m - self.origin.alt_m


def _ecef(lat_rad: float, lon_rad: float, h_m: float = 0.0) -> tuple[float, float, float]:
    s = math.sin(lat_rad)
    n = _A_M / math.sqrt(1.0 - _E2 * s * s)
    c = (n + h_m) * math.cos(lat_rad)
    return c * math.cos(lon_rad), c * math.sin(lon_rad), (n * (1.0 - _E2) + h_m) * s
