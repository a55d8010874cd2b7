"""Outbound messages as data: pure builders of pymavlink message objects (STYLE seam 5).

No socket, no clock: a builder takes everything it needs as arguments, so each one is
checked byte for byte in the tests. Setpoint builders compute the POSITION_TARGET_TYPEMASK
from what is given; an axis that is not given is ignored by the vehicle, never zero.
"""

from __future__ import annotations

import math
import struct

from ground_station.links.codec import MAVLinkMessage, mavlink
from ground_station.links.types import AltitudeFrame, MissionItem, MissionType

Message = MAVLinkMessage

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_STATE_ACTIVE = 4

# POSITION_TARGET_TYPEMASK: a set bit means "ignore this field".
IGNORE_POSITION = 0x1 | 0x2 | 0x4
IGNORE_VELOCITY = 0x8 | 0x10 | 0x20
IGNORE_ACCEL = 0x40 | 0x80 | 0x100
IGNORE_YAW = 0x400
IGNORE_YAW_RATE = 0x800

MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_FRAME_LOCAL_NED = 1

# Setpoint messages take the *_INT frames; mission items the plain ones (MAVLink spec:
# the _INT frame variants are deprecated inside MISSION_ITEM_INT).
SETPOINT_FRAME: dict[AltitudeFrame, int] = {
    AltitudeFrame.AMSL: MAV_FRAME_GLOBAL_INT,
    AltitudeFrame.RELATIVE_HOME: MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
MISSION_FRAME: dict[AltitudeFrame, int] = {
    AltitudeFrame.AMSL: MAV_FRAME_GLOBAL,
    AltitudeFrame.RELATIVE_HOME: MAV_FRAME_GLOBAL_RELATIVE_ALT,
}

PARAM_ID_LEN = 16
PARAM_SET_VALUE_OFFSET = 0  # param_value is the first field of PARAM_SET's wire payload


def gcs_heartbeat() -> Message:
    return mavlink.MAVLink_heartbeat_message(
        MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE, 3
    )


def command_long(
    target_system: int,
    target_component: int,
    command: int,
    params: tuple[float, ...] = (),
    *,
    confirmation: int = 0,
) -> Message:
    """COMMAND_LONG with up to 7 params (missing ones 0); confirmation counts retries."""
    if len(params) > 7:
        raise ValueError(f"COMMAND_LONG takes at most 7 params, got {len(params)}")
    p = [float(v) for v in params] + [0.0] * (7 - len(params))
    return mavlink.MAVLink_command_long_message(
        target_system, target_component, command, min(confirmation, 255), *p
    )


def lat_lon_int(lat_deg: float, lon_deg: float) -> tuple[int, int]:
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"lat_deg must be within [-90, 90], got {lat_deg}")
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise ValueError(f"lon_deg must be within [-180, 180], got {lon_deg}")
    return round(lat_deg * 1e7), round(lon_deg * 1e7)


def _finite3(name: str, v: tuple[float, float, float]) -> tuple[float, float, float]:
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise ValueError(f"{name} must be three finite numbers, got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def position_target_global(
    target_system: int,
    target_component: int,
    lat_deg: float,
    lon_deg: float,
    alt_m: float,
    *,
    frame: AltitudeFrame,
    velocity_ned_mps: tuple[float, float, float] | None = None,
    yaw_deg: float | None = None,
    time_boot_ms: int = 0,
) -> Message:
    """SET_POSITION_TARGET_GLOBAL_INT: a position, with optional velocity feed-forward and yaw."""
    lat_int, lon_int = lat_lon_int(lat_deg, lon_deg)
    if not math.isfinite(alt_m):
        raise ValueError(f"alt_m must be finite, got {alt_m}")
    mask = IGNORE_ACCEL | IGNORE_YAW_RATE
    vel = (0.0, 0.0, 0.0)
    if velocity_ned_mps is None:
        mask |= IGNORE_VELOCITY
    else:
        vel = _finite3("velocity_ned_mps", velocity_ned_mps)
    yaw_rad = 0.0
    if yaw_deg is None:
        mask |= IGNORE_YAW
    elif math.isfinite(yaw_deg):
        yaw_rad = math.radians(yaw_deg)
    else:
        raise ValueError(f"yaw_deg must be finite, got {yaw_deg}")
    return mavlink.MAVLink_set_position_target_global_int_message(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        SETPOINT_FRAME[frame],
        mask,
        lat_int,
        lon_int,
        float(alt_m),
        *vel,
        0.0,
        0.0,
        0.0,
        yaw_rad,
        0.0,
    )


def velocity_target_ned(
    target_system: int,
    target_component: int,
    velocity_ned_mps: tuple[float, float, float],
    *,
    yaw_deg: float | None = None,
    yaw_rate_dps: float | None = None,
    time_boot_ms: int = 0,
) -> Message:
    """SET_POSITION_TARGET_LOCAL_NED with only velocity (and optionally yaw or yaw rate)."""
    vel = _finite3("velocity_ned_mps", velocity_ned_mps)
    if yaw_deg is not None and yaw_rate_dps is not None:
        raise ValueError("give yaw_deg or yaw_rate_dps, not both")
    mask = IGNORE_POSITION | IGNORE_ACCEL
    yaw_rad = yaw_rate_rps = 0.0
    if yaw_deg is None:
        mask |= IGNORE_YAW
    else:
        yaw_rad = math.radians(yaw_deg)
    if yaw_rate_dps is None:
        mask |= IGNORE_YAW_RATE
    else:
        yaw_rate_rps = math.radians(yaw_rate_dps)
    if not (math.isfinite(yaw_rad) and math.isfinite(yaw_rate_rps)):
        raise ValueError("yaw_deg / yaw_rate_dps must be finite")
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF,
        target_system,
        target_component,
        MAV_FRAME_LOCAL_NED,
        mask,
        0.0,
        0.0,
        0.0,
        *vel,
        0.0,
        0.0,
        0.0,
        yaw_rad,
        yaw_rate_rps,
    )


def param_id(name: str) -> bytes:
    raw = name.encode("ascii", errors="strict") if name.isascii() else b""
    if not raw or len(raw) > PARAM_ID_LEN:
        raise ValueError(f"parameter name must be 1..16 ASCII characters, got {name!r}")
    return raw


def request_data_stream(
    target_system: int, target_component: int, stream_id: int, rate_hz: int
) -> Message:
    """REQUEST_DATA_STREAM: ``stream_id`` (MAV_DATA_STREAM) at ``rate_hz`` (0 stops it)."""
    if not 0 <= rate_hz <= 0xFFFF:
        raise ValueError(f"a data stream's rate is 0..65535 Hz, got {rate_hz}")
    return mavlink.MAVLink_request_data_stream_message(
        target_system, target_component, stream_id, rate_hz, 1 if rate_hz > 0 else 0
    )


def param_request_read(target_system: int, target_component: int, name: str) -> Message:
    return mavlink.MAVLink_param_request_read_message(
        target_system, target_component, param_id(name), -1
    )


def param_set(
    target_system: int, target_component: int, name: str, value_bytes: bytes, param_type: int
) -> Message:
    """PARAM_SET; ``value_bytes`` are the float field's 4 bytes (see MavlinkCodec.encode's raw)."""
    as_float: float = struct.unpack("<f", value_bytes)[0]
    return mavlink.MAVLink_param_set_message(
        target_system, target_component, param_id(name), as_float, param_type
    )


def mission_count(
    target_system: int, target_component: int, count: int, mission_type: MissionType
) -> Message:
    return mavlink.MAVLink_mission_count_message(
        target_system, target_component, count, int(mission_type)
    )


def mission_item_int(
    target_system: int,
    target_component: int,
    seq: int,
    item: MissionItem,
    mission_type: MissionType,
    *,
    current: bool = False,
) -> Message:
    # Items without a position (DO_JUMP, ...) simply leave lat/lon at 0.
    x, y = lat_lon_int(item.lat_deg, item.lon_deg)
    return mavlink.MAVLink_mission_item_int_message(
        target_system,
        target_component,
        seq,
        MISSION_FRAME[item.frame],
        item.command,
        1 if current else 0,
        1 if item.autocontinue else 0,
        float(item.param1),
        float(item.param2),
        float(item.param3),
        float(item.param4),
        x,
        y,
        float(item.alt_m),
        int(mission_type),
    )


def mission_ack(
    target_system: int, target_component: int, result: int, mission_type: MissionType
) -> Message:
    return mavlink.MAVLink_mission_ack_message(
        target_system, target_component, result, int(mission_type)
    )
