"""LinkConfig: every timing and identity knob of a link, frozen and validated at the edge.

Timings are wall-clock seconds. A simulated fleet at ``--speedup S`` runs its failsafe
timers S times faster, so the caller divides ``heartbeat_period_s`` and
``setpoint_period_s`` by S (``LinkConfig.for_speedup``): a 5 s FS_GCS_TIMEOUT is 0.25 s of
wall time at 20x.

Our system id is 255, as Mission Planner and QGroundControl use and as ArduPilot's
SYSID_MYGCS expects by default (its GCS failsafe counts only heartbeats from SYSID_MYGCS).
MAVSDK defaults to 245 for ground stations; a MAVSDK backend must either be configured
with 255 or the vehicles' SYSID_MYGCS set to 245. PX4 accepts any MAV_TYPE_GCS heartbeat.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from skyrelay.clock import check_speedup

MAV_COMP_ID_MISSIONPLANNER = 190


@dataclass(frozen=True, slots=True, kw_only=True)
class LinkConfig:
    gcs_sysid: int = 255
    gcs_compid: int = MAV_COMP_ID_MISSIONPLANNER
    heartbeat_period_s: float = 1.0
    # COMMAND_LONG: wait this long for COMMAND_ACK, then resend (confirmation + 1).
    command_timeout_s: float = 1.0
    # Retries are cheap and radios lose packets: at 10 % loss each way a request fails
    # 19 % of the time, and 5 attempts all fail 0.03 % of the time.
    command_retries: int = 4
    # A command answered IN_PROGRESS may take this long before it is given up.
    in_progress_timeout_s: float = 30.0
    # After an ACCEPTED mode/arm ack, the HEARTBEAT must show the change within this.
    confirm_timeout_s: float = 3.0
    param_timeout_s: float = 1.0
    param_retries: int = 4
    mission_timeout_s: float = 1.5
    mission_retries: int = 5
    # The latest setpoint is re-sent this often: 20 Hz, so that a rate check of ">= 10 Hz"
    # holds with margin (PX4 OFFBOARD itself needs > 2 Hz).
    setpoint_period_s: float = 0.05
    # A velocity setpoint is repeated this long, then replaced by zero velocity (hover).
    velocity_hold_s: float = 1.0
    # arm() refuses to act on a vehicle whose last HEARTBEAT is older than this.
    stale_heartbeat_s: float = 3.0
    # How many setpoint periods stream before OFFBOARD is requested.
    offboard_warmup_setpoints: int = 5

    def __post_init__(self) -> None:
        for name in ("gcs_sysid", "gcs_compid"):
            value = getattr(self, name)
            if not 1 <= value <= 255:
                raise ValueError(f"{name} must be within 1..255, got {value}")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_s") and not (math.isfinite(value) and value > 0):
                raise ValueError(f"{f.name} must be a positive number of seconds, got {value}")
            if f.name.endswith(("_retries", "_setpoints")) and not 0 <= value <= 100:
                raise ValueError(f"{f.name} must be within 0..100, got {value}")

    def for_speedup(self, speedup: float) -> LinkConfig:
        """Keep vehicle-side timers fed when simulated time runs ``speedup`` times faster."""
        check_speedup(speedup)
        return replace(
            self,
            heartbeat_period_s=self.heartbeat_period_s / speedup,
            setpoint_period_s=self.setpoint_period_s / speedup,
            velocity_hold_s=self.velocity_hold_s / speedup,
        )
