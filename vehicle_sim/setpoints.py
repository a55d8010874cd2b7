"""SET_POSITION_TARGET_* -> world-frame setpoints, and their POSITION_TARGET_* echo.

``type_mask`` bits 0-2 ignore x/y/z, 3-5 ignore vx/vy/vz, 6-8 acceleration (not
simulated, so ignored), 10 yaw, 11 yaw rate. A NaN in a used field also means "not
set". Frames: LOCAL_NED (1, from the vehicle's origin), LOCAL_OFFSET_NED (7, from where
it is now), BODY_NED (8) and BODY_OFFSET_NED (9, offsets and velocities rotated by the
heading); GLOBAL_INT (5, AMSL), GLOBAL_RELATIVE_ALT_INT (6, above home),
GLOBAL_TERRAIN_ALT_INT (11, above the ground under the target: the mission's DEM, or
the flat ground at home altitude without a mission) and their float twins 0 / 3 / 10.
Velocities are NED except in the body frames. Other frames are refused (None).

SET_ATTITUDE_TARGET (a firmware that takes it: ``Flavour.attitude_targets``) becomes the
acceleration its attitude and thrust give a point mass: the thrust, as a fraction of the
hover thrust ``MPC_THR_HOVER``, times g along the body's up axis, plus gravity; its yaw
the heading. ``type_mask`` bit 6 ignores the thrust (hover thrust), bit 7 the attitude
(body rates alone are not simulated: refused).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from planner import ned_to_enu
from vehicle_sim.codec import message_def
from vehicle_sim.dynamics import GRAVITY_MPS2
from vehicle_sim.flavour import Mode
from vehicle_sim.intents import Setpoint

if TYPE_CHECKING:
    from vehicle_sim.autopilot import Autopilot
    from vehicle_sim.mavlink_face import MavlinkFace

_NAN = math.nan
POSITION_TARGET_LOCAL_NED = message_def("POSITION_TARGET_LOCAL_NED")
POSITION_TARGET_GLOBAL_INT = message_def("POSITION_TARGET_GLOBAL_INT")
_BODY = (8, 9)


def _masked(mask: int, values: tuple[float, float, float, float, float, float]):
    x, y, z, vx, vy, vz = values
    return (
        _NAN if mask & 1 else x,
        _NAN if mask & 2 else y,
        _NAN if mask & 4 else z,
        _NAN if mask & 8 else vx,
        _NAN if mask & 16 else vy,
        _NAN if mask & 32 else vz,
    )


def _yaw(mask: int, yaw: float, yaw_rate: float) -> tuple[float, float]:
    yaw_rad = _NAN if mask & 1024 or not math.isfinite(yaw) else yaw % (2 * math.pi)
    rate = _NAN if mask & 2048 or not math.isfinite(yaw_rate) else yaw_rate
    return yaw_rad, rate


def _finite_or_nan(value: float) -> float:
    return value if math.isfinite(value) else _NAN


def _velocity_enu(ap: Autopilot, frame: int, vn: float, ve: float, vd: float):
    if frame in _BODY:  # forward, right, down -> rotate by the heading
        s, c = math.sin(ap.state.yaw_rad), math.cos(ap.state.yaw_rad)
        vn, ve = vn * c - ve * s, vn * s + ve * c
    return ned_to_enu(vn, ve, vd)


def setpoint_from_local(ap: Autopilot, msg: Any) -> Setpoint | None:
    frame = msg.coordinate_frame
    if frame not in (1, 7, 8, 9):
        return None
    n, e, d, vn, ve, vd = (
        _finite_or_nan(v) for v in _masked(msg.type_mask, (msg.x, msg.y, msg.z, msg.vx,
                                          msg.vy, msg.vz))
    )  # fmt: skip
    st = ap.state
    if frame == 1:
        ox, oy, oz = ap.origin
    else:
        ox, oy, oz = st.x_m, st.y_m, st.z_m
        if frame in _BODY:
            s, c = math.sin(st.yaw_rad), math.cos(st.yaw_rad)
            n, e = n * c - e * s, n * s + e * c
    vx, vy, vz = _velocity_enu(ap, frame, vn, ve, vd)
    yaw, rate = _yaw(msg.type_mask, msg.yaw, msg.yaw_rate)
    east, north, up = ned_to_enu(n, e, d)
    return Setpoint(ox + east, oy + north, oz + up, vx, vy, vz, yaw, rate)


def setpoint_from_global(ap: Autopilot, msg: Any) -> Setpoint | None:
    frame = msg.coordinate_frame
    if frame not in (0, 3, 5, 6, 10, 11):
        return None
    mask = msg.type_mask
    use_xy = not mask & 3
    alt = _NAN if mask & 4 or not math.isfinite(msg.alt) else msg.alt
    if use_xy:
        if abs(msg.lat_int) > 900_000_000 or abs(msg.lon_int) > 1_800_000_000:
            return None  # not a place on Earth
        x, y, _ = ap.frame.to_mission(msg.lat_int * 1e-7, msg.lon_int * 1e-7, 0.0)
    else:
        x = y = _NAN
    if math.isnan(alt):
        z = _NAN
    elif frame in (0, 5):
        z = alt - ap.frame.origin.alt_m
    elif frame in (3, 6):
        z = (ap.home or ap.origin)[2] + alt
    else:
        gx, gy = (x, y) if use_xy else (ap.state.x_m, ap.state.y_m)
        z = ap.ground.height_m(gx, gy) + alt
    _, _, _, vn, ve, vd = (
        _finite_or_nan(v) for v in _masked(mask, (0.0, 0.0, 0.0, msg.vx, msg.vy, msg.vz))
    )  # fmt: skip
    yaw, rate = _yaw(mask, msg.yaw, msg.yaw_rate)
    return Setpoint(x, y, z, ve, vn, -vd, yaw, rate)


def position_target_echo(face: MavlinkFace, now_s: float, *, local: bool) -> bytes | None:
    """The target being flown, as POSITION_TARGET_LOCAL_NED or _GLOBAL_INT (None if none)."""
    ap = face.ap
    if ap.mode is Mode.OFFBOARD:
        sp = ap.setpoint
    elif ap.mode is Mode.GUIDED:
        sp = ap.guided
    else:
        return None
    if sp is None:
        return None
    t_ms = round(now_s * 1000) & 0xFFFFFFFF
    mask = face.target_mask
    if local:
        ox, oy, oz = ap.origin
        return face.enc.pack(
            POSITION_TARGET_LOCAL_NED, t_ms, sp.y_m - oy, sp.x_m - ox, oz - sp.z_m, sp.vy_mps,
            sp.vx_mps, -sp.vz_mps, 0.0, 0.0, 0.0, sp.yaw_rad, sp.yaw_rate_rps, mask, 1,
        )  # fmt: skip
    st = ap.state
    x = st.x_m if math.isnan(sp.x_m) else sp.x_m
    y = st.y_m if math.isnan(sp.y_m) else sp.y_m
    lat, lon, alt = ap.frame.to_geodetic(x, y, sp.z_m)
    return face.enc.pack(
        POSITION_TARGET_GLOBAL_INT, t_ms, round(lat * 1e7), round(lon * 1e7), alt, sp.vy_mps,
        sp.vx_mps, -sp.vz_mps, 0.0, 0.0, 0.0, sp.yaw_rad, sp.yaw_rate_rps, mask, 5,
    )  # fmt: skip


def setpoint_from_attitude(ap: Autopilot, msg: Any) -> Setpoint | None:
    """SET_ATTITUDE_TARGET -> the acceleration setpoint it means; None if refused."""
    if msg.type_mask & 128:
        return None  # rates only
    w, x, y, z = msg.q_w, msg.q_x, msg.q_y, msg.q_z
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-6:
        return None
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    hover = ap.params["MPC_THR_HOVER"]
    thrust = hover if msg.type_mask & 64 or not math.isfinite(msg.thrust) else msg.thrust
    specific = min(max(thrust, 0.0), 1.0) / max(hover, 1e-3) * GRAVITY_MPS2
    # the body's down axis in NED is the rotation matrix's third column; thrust points up
    # it, gravity down
    a_n = -specific * 2.0 * (x * z + w * y)
    a_e = -specific * 2.0 * (y * z - w * x)
    a_d = -specific * (1.0 - 2.0 * (x * x + y * y)) + GRAVITY_MPS2
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) % (2 * math.pi)
    return Setpoint(yaw_rad=yaw, ax_mps2=a_e, ay_mps2=a_n, az_mps2=-a_d)
