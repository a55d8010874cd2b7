"""Planner commands -> global position setpoints (SET_POSITION_TARGET_GLOBAL_INT, AMSL).

A flying UAV gets a *carrot*: the point ``lead_s`` ahead of where it was last seen along
the commanded velocity V, with V itself as the velocity feed-forward. A position
controller (PX4's, ArduPilot's, the simulator's: ``v = Kp (p_sp - p) + v_ff``) then flies
V, and the short lead makes up for the age of the position it was computed from. A UAV
holding station (Occupied, or not dispatched yet) gets its station as a plain position
setpoint.

Both are safe to repeat: the links re-send the latest setpoint until it is replaced, and
a repeated carrot brings the vehicle to rest within ``V (lead_s + 1 / Kp)`` (about 17 m
at 15 m/s) of where it was last seen, never further. A vehicle whose position is stale
is held where it was last seen (no feed-forward) until news arrives.

The altitude frame is explicit: AMSL, because the mission frame's z *is* AMSL (minus the
origin's altitude, which planner.geo adds back).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ground_station.links.flavour import SpeedLimits
from planner import LocalFrame, enu_to_ned, pulled_within

FloatArray = npt.NDArray[np.float64]
CARROT_LEAD_S = 0.1  # about the age of a 10 Hz position fix plus half a control period


@dataclass(frozen=True, slots=True)
class Target:
    """Where one vehicle should go, in the mission frame (velocity None: hold there)."""

    sysid: int
    position_m: FloatArray
    velocity_mps: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class GlobalSetpoint:
    """One SET_POSITION_TARGET_GLOBAL_INT's worth: AMSL altitude, NED feed-forward."""

    sysid: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    velocity_ned_mps: tuple[float, float, float] | None


def carrot(position_m: FloatArray, velocity_mps: FloatArray, lead_s: float) -> Target:
    """The setpoint of a UAV flying ``velocity_mps`` from ``position_m`` (sysid filled later)."""
    return Target(0, position_m + velocity_mps * lead_s, velocity_mps)


def within_limits(target: Target, limits: SpeedLimits | None, lead_s: float = 0.0) -> Target:
    """The target with its feed-forward inside the vehicle's own limits: the horizontal
    part scaled down to ``horizontal_mps``, the vertical cut to ``up_mps`` / ``down_mps``
    (a position controller adds the feed-forward to what it flies, whatever its limits),
    and a carrot's position, ``lead_s`` ahead along the velocity, moved with it."""
    v = target.velocity_mps
    if v is None or limits is None:
        return target
    ve, vn, vu = (float(c) for c in v)
    h = math.hypot(ve, vn)
    scale = limits.horizontal_mps / h if h > limits.horizontal_mps else 1.0
    vu = min(max(vu, -limits.down_mps), limits.up_mps)
    if scale == 1.0 and vu == v[2]:
        return target
    limited = np.array([ve * scale, vn * scale, vu])
    return Target(target.sysid, target.position_m + (limited - v) * lead_s, limited)


def to_global(targets: Sequence[Target], frame: LocalFrame) -> list[GlobalSetpoint]:
    """Mission-frame targets -> global setpoints (planner.geo's scalar frame: a few
    microseconds a point, where the array path costs tens per call)."""
    out = []
    for t in targets:
        x, y, z = (float(c) for c in t.position_m)
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            raise ValueError(f"setpoint of sysid {t.sysid} is not finite: {t.position_m}")
        lat, lon, alt = frame.to_geodetic(x, y, z)
        vel = None
        if t.velocity_mps is not None:
            ve, vn, vu = (float(c) for c in t.velocity_mps)
            vel = enu_to_ned(ve, vn, vu) if all(map(math.isfinite, (ve, vn, vu))) else None
        out.append(GlobalSetpoint(t.sysid, lat, lon, alt, vel))
    return out


STATION_MARGIN_M = 0.1


def stations(
    base_m: FloatArray,
    nodes_m: Sequence[FloatArray],
    owners: Sequence[int | None],
    *,
    comm_range_m: float,
    agl_band_m: tuple[float, float],
    ground_m: Callable[[float, float], float],
    margin_m: float = STATION_MARGIN_M,
) -> dict[int, FloatArray]:
    """Where each relay holds: its node, moved ``margin_m`` inside the constraints.

    PSO puts most nodes exactly on the R_C boundary (and some on the altitude band's
    edge); a vehicle hovering there with centimetre errors -- GLOBAL_INT alone resolves
    1.1 cm -- would fly a link a few millimetres too long. Each station is therefore
    kept ``margin_m`` inside the band and within ``R_C - margin_m`` of the previous
    *station* (the base first), walking the chain outwards. Returns uav id -> station.
    """
    out: dict[int, FloatArray] = {}
    prev = np.asarray(base_m, dtype=np.float64)
    low, high = agl_band_m
    reach = comm_range_m - margin_m
    for node, owner in zip(nodes_m, owners, strict=True):
        s = np.array(node, dtype=np.float64)
        for _ in range(2):  # the range pull moves z a little: clamp, pull, clamp again
            ground = ground_m(float(s[0]), float(s[1]))
            s[2] = min(max(s[2], ground + low + margin_m), ground + high - margin_m)
            s = pulled_within(s, prev, reach)
        if owner is not None:
            out[owner] = s
        prev = s
    return out
