"""Telemetry builders: autopilot state -> MAVLink frames (pure functions of the state).

Units follow the message definitions: GLOBAL_POSITION_INT in degE7 / mm / cm/s (NED),
LOCAL_POSITION_NED from the vehicle's own origin (where it booted), times since boot
in *simulated* milliseconds (``time_boot_ms = round(now_s * 1000)``; at ``--speedup S``
they advance S times faster than the wall clock, like everything else).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from planner import enu_to_ned
from vehicle_sim.codec import Encoder, message_def
from vehicle_sim.dynamics import attitude_rad, battery_current_a
from vehicle_sim.flavour import Mode
from vehicle_sim.guidance import RtlPhase

if TYPE_CHECKING:
    from vehicle_sim.autopilot import Autopilot

HEARTBEAT = message_def("HEARTBEAT")
SYS_STATUS = message_def("SYS_STATUS")
GPS_RAW_INT = message_def("GPS_RAW_INT")
GLOBAL_POSITION_INT = message_def("GLOBAL_POSITION_INT")
LOCAL_POSITION_NED = message_def("LOCAL_POSITION_NED")
ATTITUDE = message_def("ATTITUDE")
VFR_HUD = message_def("VFR_HUD")
EXTENDED_SYS_STATE = message_def("EXTENDED_SYS_STATE")
BATTERY_STATUS = message_def("BATTERY_STATUS")
HOME_POSITION = message_def("HOME_POSITION")
MISSION_CURRENT = message_def("MISSION_CURRENT")
POSITION_TARGET_LOCAL_NED = message_def("POSITION_TARGET_LOCAL_NED")
POSITION_TARGET_GLOBAL_INT = message_def("POSITION_TARGET_GLOBAL_INT")
STATUSTEXT = message_def("STATUSTEXT")
AUTOPILOT_VERSION = message_def("AUTOPILOT_VERSION")
SYSTEM_TIME = message_def("SYSTEM_TIME")
EKF_STATUS_REPORT = message_def("EKF_STATUS_REPORT")
NAV_CONTROLLER_OUTPUT = message_def("NAV_CONTROLLER_OUTPUT")
GPS_GLOBAL_ORIGIN = message_def("GPS_GLOBAL_ORIGIN")

MAV_STATE_EMERGENCY = 6
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4

# SYS_STATUS sensor bits: gyro, accel, mag, baro, GPS, rate/attitude/yaw/z/xy control,
# motor outputs, AHRS, battery, pre-arm check
_GPS = 0x20
_BATTERY = 0x2000000
_PREARM = 0x10000000
_SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | _GPS | 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000
_SENSORS |= 0x200000 | _BATTERY | _PREARM
_FENCE = 0x100000
_UINT16_MAX = 0xFFFF
# EKF_STATUS_REPORT flags: attitude, velocity horiz/vert, position horiz rel/abs, vert
# abs/agl, predicted horiz rel/abs (0x37f, as a real ArduCopter with a 3D fix sends);
# without GPS: attitude, vertical velocity and position, constant-position mode (0xe5)
_EKF_GOOD, _EKF_NO_GPS = 0x37F, 0xE5


class Telemetry:
    """Builds each streamed message for one vehicle, caching the per-state geodesy."""

    __slots__ = ("_geo", "_geo_error", "_geo_state", "ap", "boot_unix_s", "enc")

    def __init__(self, ap: Autopilot, enc: Encoder, *, boot_unix_s: float | None = None) -> None:
        self.ap = ap
        self.enc = enc
        self.boot_unix_s = boot_unix_s  # UNIX time at simulated time 0 (SYSTEM_TIME), if known
        self._geo_state: object = None
        self._geo_error: object = None
        self._geo = (0.0, 0.0, 0.0)

    def latlon(self) -> tuple[float, float, float]:
        """The position estimate (GLOBAL_POSITION_INT): true plus the GPS walk, if any."""
        ap = self.ap
        st, err = ap.state, ap.gps_error
        if st is not self._geo_state or err is not self._geo_error:
            self._geo = ap.frame.to_geodetic(st.x_m + err.walk_e_m, st.y_m + err.walk_n_m, st.z_m)
            self._geo_state, self._geo_error = st, err
        return self._geo

    def heartbeat(self, now_s: float) -> bytes:
        ap = self.ap
        status = MAV_STATE_EMERGENCY if ap.state.crashed else ap.flavour.system_status(ap)
        fl = ap.flavour
        return self.enc.pack(
            HEARTBEAT, fl.custom_mode(ap.mode), 2, fl.autopilot, fl.base_mode(ap.mode, ap.armed),
            status, 3,
        )  # fmt: skip

    def sys_status(self, now_s: float) -> bytes:
        ap = self.ap
        present = _SENSORS
        health = _SENSORS | _FENCE  # the fence bit is healthy unless breached
        enabled = _SENSORS
        if not ap.faults.no_fence:
            present |= _FENCE
            if ap.fence_enabled():
                enabled |= _FENCE
        if "fence" in ap.fs_memory.active or "geofence" in ap.fs_memory.active:
            health &= ~_FENCE
        if not ap.gps_ok:
            health &= ~_GPS
        if ap.prearm_failure() is not None:
            health &= ~_PREARM
        if ap.battery_fraction() < 0.15:
            health &= ~_BATTERY
        volts = ap.battery_voltage()
        amps = battery_current_a(ap.state, ap.dyn)
        remaining = round(100 * ap.battery_fraction())
        return self.enc.pack(
            SYS_STATUS, present, enabled, health, 200, round(volts * 1000),
            round(amps * 100), 0, 0, 0, 0, 0, 0, remaining, 0, 0, 0,
        )  # fmt: skip

    def gps_raw_int(self, now_s: float) -> bytes:
        ap = self.ap
        st = ap.state
        usec = round(now_s * 1e6)
        ground = math.hypot(st.vx_mps, st.vy_mps)
        cog = round(math.degrees(math.atan2(st.vx_mps, st.vy_mps)) % 360 * 100) % 36000
        if not ap.gps_ok:
            return self.enc.pack(
                GPS_RAW_INT, usec, 0, 0, 0, _UINT16_MAX, _UINT16_MAX, 0, _UINT16_MAX, 1, 0, 0,
                0, 0, 0, 0, 0,
            )  # fmt: skip
        err = ap.gps_error
        lat, lon, alt = ap.frame.to_geodetic(st.x_m + err.raw_e_m, st.y_m + err.raw_n_m,
                                             st.z_m + err.raw_u_m)  # fmt: skip
        noise = ap.gps_noise
        if noise is None:  # an exact fix still reads like a good receiver
            eph, epv, h_acc_mm, v_acc_mm = 80, 120, 500, 800
        else:
            eph, epv = round(noise.hdop * 100), round(noise.vdop * 100)
            h_acc_mm, v_acc_mm = round(noise.sigma_h_m * 1000), round(noise.sigma_v_m * 1000)
        return self.enc.pack(
            GPS_RAW_INT, usec, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            min(eph, _UINT16_MAX - 1), min(epv, _UINT16_MAX - 1), round(ground * 100), cog, 3,
            12, round(alt * 1000), h_acc_mm, v_acc_mm, 200, 0, 0,
        )  # fmt: skip

    def global_position_int(self, now_s: float) -> bytes:
        ap = self.ap
        st = ap.state
        lat, lon, alt = self.latlon()
        home_z = (ap.home or ap.origin)[2]
        hdg = round(math.degrees(st.yaw_rad) * 100) % 36000
        vn, ve, vd = enu_to_ned(st.vx_mps, st.vy_mps, st.vz_mps)
        return self.enc.pack(
            GLOBAL_POSITION_INT, round(now_s * 1000) & 0xFFFFFFFF, round(lat * 1e7),
            round(lon * 1e7), round(alt * 1000), round((st.z_m - home_z) * 1000),
            _i16(vn * 100), _i16(ve * 100), _i16(vd * 100), hdg,
        )  # fmt: skip

    def local_position_ned(self, now_s: float) -> bytes:
        ap = self.ap
        st = ap.state
        ox, oy, oz = ap.origin
        err = ap.gps_error  # the estimate, as GLOBAL_POSITION_INT
        n, e, d = enu_to_ned(st.x_m + err.walk_e_m - ox, st.y_m + err.walk_n_m - oy, st.z_m - oz)
        return self.enc.pack(
            LOCAL_POSITION_NED, round(now_s * 1000) & 0xFFFFFFFF, n, e, d,
            *enu_to_ned(st.vx_mps, st.vy_mps, st.vz_mps),
        )  # fmt: skip

    def attitude(self, now_s: float) -> bytes:
        st = self.ap.state
        roll, pitch = attitude_rad(st, self.ap.dyn)
        yaw = st.yaw_rad if st.yaw_rad <= math.pi else st.yaw_rad - 2 * math.pi
        return self.enc.pack(
            ATTITUDE, round(now_s * 1000) & 0xFFFFFFFF, roll, pitch, yaw, 0.0, 0.0,
            st.yaw_rate_rps,
        )  # fmt: skip

    def vfr_hud(self, now_s: float) -> bytes:
        ap = self.ap
        st = ap.state
        ground = math.hypot(st.vx_mps, st.vy_mps)
        air = math.hypot(st.vx_mps - ap.dyn.wind_e_mps, st.vy_mps - ap.dyn.wind_n_mps)
        _, _, alt = self.latlon()
        throttle = 0 if not st.motors_on else (10 if st.on_ground else 50)
        heading = round(math.degrees(st.yaw_rad)) % 360
        return self.enc.pack(VFR_HUD, air, ground, alt, st.vz_mps, heading, throttle)

    def extended_sys_state(self, now_s: float) -> bytes:
        return self.enc.pack(EXTENDED_SYS_STATE, 0, self.landed_state())

    def landed_state(self) -> int:
        ap = self.ap
        st = ap.state
        if st.on_ground or st.crashed:
            return LANDED_ON_GROUND
        if ap.busy_taking_off():
            return LANDED_TAKEOFF
        if ap.mode is Mode.LAND or (ap.mode is Mode.RTL and ap.rtl_phase is RtlPhase.LAND):
            return LANDED_LANDING
        return LANDED_IN_AIR

    def battery_status(self, now_s: float) -> bytes:
        ap = self.ap
        frac = ap.battery_fraction()
        cells = ap.dyn.battery_cells
        cell_mv = round(ap.battery_voltage() / cells * 1000)
        volts = [cell_mv] * min(cells, 10) + [_UINT16_MAX] * (10 - min(cells, 10))
        amps = battery_current_a(ap.state, ap.dyn)
        hours_left = ap.battery_remaining_mah() / 1000 / max(amps, 0.1)
        if frac < 0.05:
            charge = 4
        elif frac < 0.07:
            charge = 3
        elif frac < 0.15:
            charge = 2
        else:
            charge = 1
        return self.enc.pack(
            BATTERY_STATUS, round(ap.state.used_mah), -1, 0x7FFF, *volts, round(amps * 100), 0, 1,
            1, round(100 * frac), round(hours_left * 3600), charge, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def home_position(self, now_s: float) -> bytes | None:
        ap = self.ap
        if ap.home is None:
            return None
        hx, hy, hz = ap.home
        lat, lon, alt = ap.frame.to_geodetic(hx, hy, hz)
        ox, oy, oz = ap.origin
        return self.enc.pack(
            HOME_POSITION, round(lat * 1e7), round(lon * 1e7), round(alt * 1000), hy - oy, hx - ox,
            oz - hz, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, round(now_s * 1e6),
        )  # fmt: skip

    def mission_current(self, now_s: float) -> bytes:
        ap = self.ap
        total = len(ap.mission)
        if total == 0:
            state = 1
        elif ap.mission_seq >= total:
            state = 5
        elif ap.mode is Mode.MISSION:
            state = 3
        else:
            state = 2
        seq = min(ap.mission_seq, max(total - 1, 0))
        return self.enc.pack(MISSION_CURRENT, seq, total, state, int(ap.mode is Mode.MISSION))

    def system_time(self, now_s: float) -> bytes:
        # UNIX time comes from GPS: 0 until there is a fix, as ArduPilot and PX4 send
        boot_unix_s = self.boot_unix_s
        known = boot_unix_s is not None and self.ap.gps_ok
        unix_us = round((boot_unix_s + now_s) * 1e6) if known and boot_unix_s is not None else 0
        return self.enc.pack(SYSTEM_TIME, unix_us, round(now_s * 1000) & 0xFFFFFFFF)

    def ekf_status_report(self, now_s: float) -> bytes:
        flags = _EKF_GOOD if self.ap.gps_ok else _EKF_NO_GPS
        return self.enc.pack(EKF_STATUS_REPORT, 0.04, 0.02, 0.03, 0.08, 0.01, flags, 0.0)

    def nav_controller_output(self, now_s: float) -> bytes:
        """ArduCopter's navigation state: attitude target, bearing and distance to the
        position target of the step just flown (none: 0 m, bearing of the heading)."""
        ap = self.ap
        st = ap.state
        d = ap.last_demand
        roll, pitch = attitude_rad(st, ap.dyn)
        heading = math.degrees(st.yaw_rad if math.isnan(d.yaw_rad) else d.yaw_rad)
        dist_m, bearing, alt_err = 0.0, heading, 0.0
        if not (math.isnan(d.x_m) or math.isnan(d.y_m)):
            dx, dy = d.x_m - st.x_m, d.y_m - st.y_m
            dist_m = math.hypot(dx, dy)
            bearing = math.degrees(math.atan2(dx, dy)) if dist_m > 0.05 else heading
        if not math.isnan(d.z_m):
            alt_err = d.z_m - st.z_m
        return self.enc.pack(
            NAV_CONTROLLER_OUTPUT, math.degrees(roll), math.degrees(pitch), alt_err, 0.0, 0.0,
            _i16(((heading + 180) % 360) - 180), _i16(((bearing + 180) % 360) - 180),
            min(round(dist_m), _UINT16_MAX),
        )  # fmt: skip

    def gps_global_origin(self, now_s: float) -> bytes | None:
        """Where the EKF's local frame starts (LOCAL_POSITION_NED's origin); None without GPS."""
        ap = self.ap
        if not ap.gps_ok:
            return None
        lat, lon, alt = ap.frame.to_geodetic(*ap.origin)
        return self.enc.pack(GPS_GLOBAL_ORIGIN, round(lat * 1e7), round(lon * 1e7),
                             round(alt * 1000), round(now_s * 1e6))  # fmt: skip

    def banner(self) -> list[str]:
        """ArduCopter's version banner (sent at boot and before a parameter download)."""
        sw = self.ap.flavour.flight_sw_version
        version = f"{sw >> 24}.{(sw >> 16) & 0xFF}.{(sw >> 8) & 0xFF}"
        return [f"ArduCopter V{version} (5eed{self.ap.sysid:04x})", "Frame: QUAD/X"]

    def statustext(self, severity: int, text: str) -> bytes:
        raw = text.encode("ascii", errors="replace")[:50]
        return self.enc.pack(STATUSTEXT, severity, raw, 0, 0)

    def autopilot_version(self, now_s: float, capabilities: int) -> bytes:
        ap = self.ap
        sw = ap.flavour.flight_sw_version
        zeros8 = [0] * 8
        return self.enc.pack(
            AUTOPILOT_VERSION, capabilities, 0x5EED0000 + ap.sysid, sw, sw, 0, 0, 0, 0,
            *zeros8, *zeros8, *zeros8, *([0] * 18),
        )  # fmt: skip


def _i16(value: float) -> int:
    return max(-32768, min(32767, round(value)))
