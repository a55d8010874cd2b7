"""Geodetic <-> mission-frame conversions: the one place where frames meet.

The mission frame is a local east-north plane anchored at a geodetic origin, in metres
(x east, y north), with heights kept as absolute altitudes: ``z`` is metres above mean
sea level minus ``origin.alt_m`` (normally 0, so ``z`` *is* AMSL). Keeping z absolute
rather than "up from the tangent plane" means terrain heights from the DEM and vehicle
altitudes compare directly; over the few kilometres of a mission the Earth's curvature
(about 0.08 m at 1 km) is far below GPS noise.

MAVLink's LOCAL_NED is north-east-down from each vehicle's own origin; the helpers at the
bottom convert between the mission frame's ENU offsets and NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pymap3d

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The geodetic point where the mission frame's x = y = 0 and z = 0 lie."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"lat_deg must be within [-90, 90], got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"lon_deg must be within [-180, 180], got {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"alt_m must be finite, got {self.alt_m}")


def mission_to_geodetic(
    x_m: npt.ArrayLike, y_m: npt.ArrayLike, z_m: npt.ArrayLike, origin: GeoOrigin
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Mission-frame (x east, y north, z) -> (lat_deg, lon_deg, alt_amsl_m)."""
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    z = np.asarray(z_m, dtype=np.float64)
    lat, lon, _ = pymap3d.enu2geodetic(x, y, np.zeros_like(x), origin.lat_deg, origin.lon_deg, 0.0)
    return np.asarray(lat, np.float64), np.asarray(lon, np.float64), z + origin.alt_m


def geodetic_to_mission(
    lat_deg: npt.ArrayLike, lon_deg: npt.ArrayLike, alt_amsl_m: npt.ArrayLike, origin: GeoOrigin
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(lat_deg, lon_deg, alt_amsl_m) -> mission-frame (x east, y north, z)."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    lon = np.asarray(lon_deg, dtype=np.float64)
    alt = np.asarray(alt_amsl_m, dtype=np.float64)
    # The forward map projects from the tangent plane (up = 0); a point on the ellipsoid
    # lies below that plane, so find the height whose ENU "up" is 0 (two fixed-point
    # steps reach micrometres over tens of kilometres) and the round trip is exact.
    h = np.zeros_like(lat)
    for _ in range(2):
        e, n, u = pymap3d.geodetic2enu(lat, lon, h, origin.lat_deg, origin.lon_deg, 0.0)
        h = h - u
    e, n, _ = pymap3d.geodetic2enu(lat, lon, h, origin.lat_deg, origin.lon_deg, 0.0)
    return np.asarray(e, np.float64), np.asarray(n, np.float64), alt - origin.alt_m


def origin_placing(
    lat_deg: float, lon_deg: float, xy_m: tuple[float, float], *, alt_m: float = 0.0
) -> GeoOrigin:
    """The origin (at altitude ``alt_m``) from which (lat, lon) lies at mission-frame
    ``xy_m``: where a vehicle's home puts a mission without an origin of its own.

    Kilometres from the origin the tangent plane is not symmetric (walking -x, -y from
    the point does not land on the origin to metres), so the guess is refined until the
    point maps onto ``xy_m`` within 0.1 mm.
    """
    bx, by = float(xy_m[0]), float(xy_m[1])
    lat, lon, _ = mission_to_geodetic(-bx, -by, 0.0, GeoOrigin(lat_deg, lon_deg))
    origin = GeoOrigin(float(lat), float(lon), alt_m)
    for _ in range(10):
        x, y, _ = geodetic_to_mission(lat_deg, lon_deg, 0.0, origin)
        ex, ey = bx - float(x), by - float(y)
        if math.hypot(ex, ey) < 1e-4:
            break
        lat, lon, _ = mission_to_geodetic(-ex, -ey, 0.0, origin)
        origin = GeoOrigin(float(lat), float(lon), alt_m)
    return origin


def pulled_within(point: FloatArray, anchor: FloatArray, reach_m: float) -> FloatArray:
    """``point``, or where the segment from ``anchor`` to it leaves the sphere of radius
    ``reach_m`` round ``anchor`` (a relay's station, a repair candidate: within radio
    range of the node before it)."""
    gap = float(np.linalg.norm(point - anchor))
    if gap <= reach_m:
        return point
    pulled: FloatArray = anchor + (point - anchor) * (reach_m / gap)
    return pulled


def enu_to_ned(east: float, north: float, up: float) -> tuple[float, float, float]:
    """ENU offsets -> NED offsets (MAVLink LOCAL_NED)."""
    return north, east, -up


def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    """NED offsets (MAVLink LOCAL_NED) -> ENU offsets."""
    return east, north, -down


def aeqd_proj(origin: GeoOrigin) -> str:
    """PROJ string of the azimuthal-equidistant plane centred on ``origin``.

    Within a few kilometres of its centre this plane equals the local ENU tangent plane
    to millimetres, so a DEM reprojected onto it is a regular grid in the mission frame.
    """
    return (
        f"+proj=aeqd +lat_0={origin.lat_deg!r} +lon_0={origin.lon_deg!r} "
        "+x_0=0 +y_0=0 +ellps=WGS84 +units=m +no_defs"
    )


# --- scalar fast path --------------------------------------------------------------------
# The same conversion on plain floats: pymap3d's array path costs tens of microseconds a
# call, far too much for 10 Hz telemetry of hundreds of vehicles. A test checks that the
# two agree to a millimetre.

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
