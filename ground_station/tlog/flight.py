"""Flight metrics of one vehicle from its series (pure numpy, no I/O).

Definitions (the report states them too):

- armed time: from each HEARTBEAT saying armed to the next saying disarmed (or the end);
- airborne: EXTENDED_SYS_STATE's landed state (in air, taking off, landing) when the
  vehicle sends it, else armed with GLOBAL_POSITION_INT's relative altitude above
  ``AIRBORNE_ALT_M``; flight time sums position intervals airborne at both ends;
- distance: horizontal path length over position intervals armed at both ends;
  intervals longer than ``MAX_GAP_S`` (a telemetry dropout) or faster than
  ``MAX_SPEED_MPS`` (a GPS glitch) are left out of both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.links.names import gps_fix_name
from ground_station.tlog.analysis import VehicleSeries

FloatArray = npt.NDArray[np.float64]

AIRBORNE_ALT_M = 1.0
MAX_GAP_S = 5.0
MAX_SPEED_MPS = 100.0
EARTH_RADIUS_M = 6_371_008.8
_AIRBORNE_LANDED_STATES = (2, 3, 4)  # MAV_LANDED_STATE IN_AIR, TAKEOFF, LANDING


def num(x: float | np.floating[Any] | None, digits: int = 3) -> float | None:
    """A JSON-safe rounded float (None for NaN or missing)."""
    if x is None:
        return None
    value = float(x)
    return round(value, digits) if math.isfinite(value) else None


def step_at(times: FloatArray, values: npt.NDArray[Any], t: FloatArray, before: Any) -> Any:
    """Value of a step function (``values[i]`` from ``times[i]`` on) at each ``t``."""
    if len(times) == 0:
        return np.full(t.shape, before)
    order = np.argsort(times, kind="stable")  # log timestamps are not always monotonic
    times, values = times[order], values[order]
    idx = np.searchsorted(times, t, side="right") - 1
    return np.where(idx >= 0, values[np.clip(idx, 0, None)], before)


def horizontal_steps_m(lat_deg: FloatArray, lon_deg: FloatArray) -> FloatArray:
    """Distances between successive fixes (local flat-earth; metres over ~0.2 s apart)."""
    lat = np.radians(lat_deg)
    dlat = np.diff(lat)
    dlon = np.diff(np.radians(lon_deg)) * np.cos((lat[1:] + lat[:-1]) / 2)
    result: FloatArray = EARTH_RADIUS_M * np.hypot(dlat, dlon)
    return result


def _changes(
    hb: list[tuple[float, str, bool]],
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    timeline: list[dict[str, Any]] = []
    arming: list[dict[str, Any]] = []
    mode, armed = None, None
    for t, name, is_armed in hb:
        if name != mode:
            timeline.append({"t_s": num(t), "mode": name})
            mode = name
        if is_armed != armed and (armed is not None or is_armed):
            arming.append({"t_s": num(t), "event": "armed" if is_armed else "disarmed"})
        armed = is_armed
    return timeline, arming


def _armed_time_s(hb: list[tuple[float, str, bool]], end_s: float) -> float:
    total, since = 0.0, None
    for t, _, armed in hb:
        if armed and since is None:
            since = t
        elif not armed and since is not None:
            total += max(0.0, t - since)  # a clock set back between the two: nothing
            since = None
    return total + (max(0.0, end_s - since) if since is not None else 0.0)


def _battery(v: VehicleSeries) -> dict[str, Any]:
    s = np.asarray(v.sys_status, np.float64).reshape(-1, 4)
    b = np.asarray(v.battery, np.float64).reshape(-1, 3)

    def first_last_min(col: FloatArray) -> tuple[float | None, float | None, float | None]:
        ok = col[np.isfinite(col)]
        return (num(ok[0]), num(ok[-1]), num(ok.min())) if ok.size else (None, None, None)

    v0, v1, vmin = first_last_min(s[:, 1])
    p0, p1, pmin = first_last_min(s[:, 3] if s.size else b[:, 1])
    currents = s[:, 2][np.isfinite(s[:, 2])]
    consumed = b[:, 2][np.isfinite(b[:, 2])]
    return {
        "voltage_start_v": v0,
        "voltage_end_v": v1,
        "voltage_min_v": vmin,
        "remaining_start_pct": p0,
        "remaining_end_pct": p1,
        "remaining_min_pct": pmin,
        "current_max_a": num(currents.max()) if currents.size else None,
        "consumed_mah": num(consumed[-1]) if consumed.size else None,
    }


def _gps(v: VehicleSeries) -> dict[str, Any]:
    g = np.asarray(v.gps, np.float64).reshape(-1, 4)
    if not g.size:
        return {"samples": 0}
    fixes, counts = np.unique(g[:, 1].astype(int), return_counts=True)
    sats, hdop = g[:, 2][np.isfinite(g[:, 2])], g[:, 3][np.isfinite(g[:, 3])]
    first_3d = g[g[:, 1] >= 3, 0]
    return {
        "samples": len(g),
        "fix_share_pct": {
            gps_fix_name(int(f)): num(100 * c / len(g), 1)
            for f, c in zip(fixes, counts, strict=True)
        },
        "first_3d_fix_t_s": num(first_3d[0]) if first_3d.size else None,
        "satellites_min": int(sats.min()) if sats.size else None,
        "satellites_max": int(sats.max()) if sats.size else None,
        "hdop_min": num(hdop.min()) if hdop.size else None,
        "hdop_median": num(np.median(hdop)) if hdop.size else None,
    }


def airborne_mask(v: VehicleSeries, pos: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether the vehicle was airborne at each position sample (definitions above)."""
    t = pos[:, 0]
    if v.landed:
        lt = np.array([x[0] for x in v.landed])
        ls = np.array([x[1] for x in v.landed])
        state = step_at(lt, ls, t, 0)
        mask: npt.NDArray[np.bool_] = np.isin(state, _AIRBORNE_LANDED_STATES)
        return mask
    return armed_mask(v, t) & (pos[:, 4] > AIRBORNE_ALT_M)


def armed_mask(v: VehicleSeries, t: FloatArray) -> npt.NDArray[np.bool_]:
    ht = np.array([x[0] for x in v.heartbeat], np.float64)
    ha = np.array([x[2] for x in v.heartbeat], bool)
    mask: npt.NDArray[np.bool_] = np.asarray(step_at(ht, ha, t, False), bool)
    return mask


def vehicle_summary(v: VehicleSeries, end_s: float) -> dict[str, Any]:
    """The report's section for one vehicle (JSON-ready)."""
    timeline, arming = _changes(v.heartbeat)
    pos = v.positions()
    flight_s = distance_m = 0.0
    alt: dict[str, float | None] = dict.fromkeys(
        ("max_alt_rel_m", "max_alt_amsl_m", "max_groundspeed_mps")
    )
    if len(pos) >= 1:
        alt = {
            "max_alt_rel_m": num(pos[:, 4].max()),
            "max_alt_amsl_m": num(pos[:, 3].max()),
            "max_groundspeed_mps": num(np.hypot(pos[:, 5], pos[:, 6]).max()),
        }
    if len(pos) >= 2:
        dt = np.diff(pos[:, 0])
        steps = horizontal_steps_m(pos[:, 1], pos[:, 2])
        with np.errstate(divide="ignore", invalid="ignore"):
            sane = (dt > 0) & (dt <= MAX_GAP_S) & (steps / dt <= MAX_SPEED_MPS)
        air = airborne_mask(v, pos)
        armed = armed_mask(v, pos[:, 0])
        flight_s = float(dt[sane & air[1:] & air[:-1]].sum())
        distance_m = float(steps[sane & armed[1:] & armed[:-1]].sum())
    return {
        "sysid": v.sysid,
        "compid": v.compid,
        "autopilot": v.autopilot,
        "vehicle_type": v.vehicle_type,
        "heartbeats": len(v.heartbeat),
        "position_samples": len(pos),
        "flight_time_s": num(flight_s, 1),
        "armed_time_s": num(_armed_time_s(v.heartbeat, end_s), 1),
        "distance_m": num(distance_m, 1),
        **alt,
        "home": None
        if v.home is None
        else {"lat_deg": v.home[0], "lon_deg": v.home[1], "alt_amsl_m": num(v.home[2])},
        "modes": timeline,
        "arming": arming,
        "battery": _battery(v),
        "gps": _gps(v),
    }
