"""Which telemetry each flavour streams, at what default rate, and in which ArduPilot group.

``streams_for(flavour)`` maps a message id to the :class:`~vehicle_sim.telemetry.Telemetry`
method that builds it and its default rate in simulated Hz (0: only when a ground
station asks, by SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM, as the firmware does for
the messages it sends on request only). ``DATA_STREAMS`` are ArduCopter's
REQUEST_DATA_STREAM groups (the SRx_ parameters: ArduCopter/GCS_Mavlink.cpp
``STREAM_*_msgs``), restricted to what a simulated vehicle has: no raw IMU, RC or servo
outputs, terrain database, AHRS internals or board health.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from vehicle_sim.flavour import Flavour

# message id -> (Telemetry method, default rate in simulated Hz), both flavours
COMMON_STREAMS: dict[int, tuple[str, float]] = {
    1: ("sys_status", 2.0),
    24: ("gps_raw_int", 2.0),
    33: ("global_position_int", 10.0),
    32: ("local_position_ned", 10.0),
    30: ("attitude", 10.0),
    74: ("vfr_hud", 4.0),
    245: ("extended_sys_state", 2.0),
    147: ("battery_status", 1.0),
    242: ("home_position", 0.5),
    42: ("mission_current", 1.0),
    85: ("position_target_local_ned", 4.0),
    87: ("position_target_global_int", 4.0),
    2: ("system_time", 0.0),
}
# ArduPilot only (ardupilotmega / common messages PX4 does not send)
ARDUPILOT_STREAMS: dict[int, tuple[str, float]] = {
    193: ("ekf_status_report", 0.0),
    62: ("nav_controller_output", 0.0),
}
STREAMS = {**COMMON_STREAMS, **ARDUPILOT_STREAMS}  # every stream either flavour has
STREAM_NAMES = {
    "SYS_STATUS": 1, "GPS_RAW_INT": 24, "GLOBAL_POSITION_INT": 33, "LOCAL_POSITION_NED": 32,
    "ATTITUDE": 30, "VFR_HUD": 74, "EXTENDED_SYS_STATE": 245, "BATTERY_STATUS": 147,
    "HOME_POSITION": 242, "MISSION_CURRENT": 42, "POSITION_TARGET_LOCAL_NED": 85,
    "POSITION_TARGET_GLOBAL_INT": 87, "SYSTEM_TIME": 2, "EKF_STATUS_REPORT": 193,
    "NAV_CONTROLLER_OUTPUT": 62,
}  # fmt: skip
# REQUEST_DATA_STREAM id -> message ids: RAW_SENSORS 1, EXTENDED_STATUS 2, RC_CHANNELS 3,
# RAW_CONTROLLER 4, POSITION 6, EXTRA1 10, EXTRA2 11, EXTRA3 12 (0 = all of them)
DATA_STREAMS: dict[int, tuple[int, ...]] = {
    1: (), 2: (1, 24, 42, 62, 87), 3: (), 4: (), 6: (33, 32), 10: (30,), 11: (74,),
    12: (2, 147, 193, 245),
}  # fmt: skip


def streams_for(flavour: Flavour) -> dict[int, tuple[str, float]]:
    """The streams a vehicle of ``flavour`` has (message id -> builder, default Hz)."""
    return dict(flavour.streams)


def data_stream_ids(stream_id: int, available: dict[int, tuple[str, float]]) -> tuple[int, ...]:
    """The message ids a REQUEST_DATA_STREAM for ``stream_id`` switches (0 = all)."""
    if stream_id == 0:
        ids = tuple(mid for group in DATA_STREAMS.values() for mid in group)
    else:
        ids = DATA_STREAMS.get(stream_id, ())
    return tuple(mid for mid in ids if mid in available)
