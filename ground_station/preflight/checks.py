"""Pre-flight checks of a real flight, as pure functions of what the vehicles said.

``skyrelay gcs --real`` arms nothing until every vehicle passes every check below, in this
order (the order a refusal names: the most specific cause first):

=========  =================================================================================
link       a live vehicle, not a recording: a fresh HEARTBEAT, ``time_boot_ms`` advancing at
           the pace of our own clock, packets still arriving, and an answer (COMMAND_ACK,
           AUTOPILOT_VERSION) to a request we sent -- a replayed tlog answers nothing
autopilot  ArduPilot or PX4 (HEARTBEAT.autopilot), a vehicle that hovers, disarmed
gps        a 3D fix (GPS_RAW_INT)
battery    charge above the mission's ``uav.battery_reserve_pct``
health     SYS_STATUS heard; every sensor present and enabled is healthy (GPS, battery and
           geofence have their own rows), PREARM_CHECK included
home       HOME_POSITION known
terrain    home's AMSL altitude against the DEM under it: the offset is shown, a warning
           past ``terrain_warn_m``, a refusal past ``terrain_refuse_m`` (every setpoint is
           AMSL = DEM + AGL, so an offset is flown as a height error)
failsafe   what a lost link does: ArduPilot FS_GCS_ENABLE (and SYSID_MYGCS = our system
           id), PX4 NAV_DLL_ACT / COM_DL_LOSS_T and COM_OF_LOSS_T / COM_OBL_RC_ACT, said
           in plain words for a relay at its node ("on GCS loss this vehicle will: RTL at
           15 m after 5 s"); one that would land there is refused unless accepted
geofence   the mission's fence (:func:`mission_fence`) uploaded, its ceiling and reach set
           (FENCE_* / GF_*), a breach action that acts; no fence support fails
=========  =================================================================================

The I/O that gathers the inputs (and uploads the fence) is :mod:`preflight`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ground_station.links import (
    SENSOR_BATTERY,
    SENSOR_GEOFENCE,
    SENSOR_GPS,
    SENSOR_PREARM_CHECK,
    Flavour,
    HomePosition,
    Telemetry,
)
from ground_station.links.flavour import DATA_STREAM_FALLBACK
from ground_station.links.flavours import strategy_for
from ground_station.links.names import (
    MULTIROTOR_TYPES,
    VTOL_TYPES,
    gps_fix_name,
    vehicle_type_name,
)
from planner import GeoOrigin, Mission, geodetic_to_mission, mission_to_geodetic

CHECKS = (
    "link", "streams", "autopilot", "gps", "battery", "health", "home", "terrain", "failsafe",
    "geofence",
)  # fmt: skip


class Status(StrEnum):
    OK = "ok"
    WARN = "warn"
    FAIL = "FAIL"
    SKIP = "skip"  # not tried: an earlier check of the vehicle failed


@dataclass(frozen=True, slots=True)
class Check:
    name: str
    status: Status
    detail: str

    def __post_init__(self) -> None:
        if self.name not in CHECKS:
            raise ValueError(f"name must be one of {', '.join(CHECKS)}, got {self.name!r}")

    @property
    def passed(self) -> bool:
        return self.status in (Status.OK, Status.WARN)


def ok(name: str, detail: str) -> Check:
    return Check(name, Status.OK, detail)


def fail(name: str, detail: str) -> Check:
    return Check(name, Status.FAIL, detail)


def skip(name: str, because: str) -> Check:
    return Check(name, Status.SKIP, f"not tried: {because}")


@dataclass(frozen=True, slots=True)
class VehicleReport:
    sysid: int
    checks: tuple[Check, ...]

    @property
    def failures(self) -> tuple[Check, ...]:
        return tuple(c for c in self.checks if not c.passed)

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)


@dataclass(frozen=True, slots=True, kw_only=True)
class PreflightParams:
    """Thresholds of the checks; times are mission (simulated) seconds."""

    battery_reserve_pct: float = 30.0
    heartbeat_fresh_s: float = 3.0  # a HEARTBEAT older than this is stale (1 Hz nominal)
    liveness_window_s: float = 2.0  # how long time_boot_ms is watched
    # time_boot_ms must advance at between 1/2 and 2 times our clock's pace: a recording
    # played faster or slower than life, or a fleet at another --speedup, does not
    boot_rate_factor: float = 2.0
    settle_s: float = 5.0  # how long to wait for SYS_STATUS, GPS, battery, home to arrive
    terrain_warn_m: float = 10.0
    terrain_refuse_m: float = 30.0
    fence_margin_m: float = 20.0  # beyond the mission's reach and ceiling
    gcs_sysid: int = 255  # ours: ArduPilot's GCS failsafe must listen to it (SYSID_MYGCS)
    # the operator accepts relays that land where they are when the ground station goes
    landing_in_place_accepted: bool = False

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if isinstance(value, bool):
                continue
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a non-negative number, got {value}")
        if not self.battery_reserve_pct < 100:
            raise ValueError(
                f"battery_reserve_pct must be below 100, got {self.battery_reserve_pct}"
            )
        if self.boot_rate_factor <= 1:
            raise ValueError(f"boot_rate_factor must be above 1, got {self.boot_rate_factor}")
        if self.terrain_refuse_m < self.terrain_warn_m:
            raise ValueError(
                f"terrain_refuse_m ({self.terrain_refuse_m}) must be at least terrain_warn_m "
                f"({self.terrain_warn_m})"
            )


# --- link ----------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Liveness:
    """What was seen of one vehicle while it was watched (mission-clock seconds)."""

    heartbeat_age_s: float | None  # at the end of the watch
    boot_first_ms: int | None  # the first time_boot_ms that changed during the watch
    boot_last_ms: int | None  # the last one
    watched_s: float  # our clock between the arrivals of those two
    packets: int  # received during the watch
    answer_error: str | None  # None: the vehicle answered our request


def check_link(live: Liveness, params: PreflightParams) -> Check:
    name = "link"
    age = live.heartbeat_age_s
    if age is None:
        return fail(name, "no HEARTBEAT")
    if age > params.heartbeat_fresh_s:
        return fail(name, f"HEARTBEAT {age:.1f} s old (stale past {params.heartbeat_fresh_s:g} s)")
    if live.packets <= 0:
        return fail(name, "no packet arrived while watched: the stream is frozen")
    if live.boot_first_ms is None or live.boot_last_ms is None:
        return fail(name, "time_boot_ms did not advance while watched (GLOBAL_POSITION_INT)")
    advance_s = (live.boot_last_ms - live.boot_first_ms) / 1000.0
    if advance_s <= 0:
        return fail(name, f"time_boot_ms went from {live.boot_first_ms} to {live.boot_last_ms}: "
                    "a replayed or rebooted stream")  # fmt: skip
    if live.watched_s <= 0:
        return fail(name, "time_boot_ms did not advance while watched (GLOBAL_POSITION_INT)")
    rate = advance_s / live.watched_s
    k = params.boot_rate_factor
    if not 1 / k <= rate <= k:
        return fail(name, f"time_boot_ms ran {rate:.2f}x our clock: a recording played at "
                    "another pace, or a fleet at another --speedup")  # fmt: skip
    if live.answer_error is not None:
        return fail(name, f"no answer to our request ({live.answer_error}): a recording, or a "
                    "link that only receives")  # fmt: skip
    return ok(name, f"HEARTBEAT {age:.1f} s old, time_boot_ms at {rate:.2f}x our clock, "
              f"{live.packets} packets, answered AUTOPILOT_VERSION")  # fmt: skip


def check_streams(
    rates_hz: Mapping[str, float],
    asked: Mapping[str, str | None],
    heard: Mapping[str, int],
    window_s: float,
) -> Check:
    """What came of asking for the telemetry streams (``rates_hz``): ``asked`` says which
    requests the vehicle refused and why (a stream missing from it was not asked: the
    vehicle stopped answering), ``heard`` how many of each arrived in the ``window_s``
    after. A warning at worst: the checks that read the streams fail on their own."""
    name = "streams"
    wanted = {s: hz for s, hz in rates_hz.items() if hz > 0}
    if not asked:
        return Check(name, Status.WARN, "not asked: the vehicle did not answer")
    regrouped = [f"{s} ({why.removeprefix(DATA_STREAM_FALLBACK)})" for s, why in asked.items()
                 if why is not None and why.startswith(DATA_STREAM_FALLBACK)]  # fmt: skip
    refused = [f"{s} ({why})" for s, why in asked.items()
               if why is not None and not why.startswith(DATA_STREAM_FALLBACK)]  # fmt: skip
    came, slow = [], []
    for stream, hz in wanted.items():
        n = heard.get(stream, 0)
        came.append(f"{stream} {n / window_s:.1f}/{hz:g}" if window_s > 0 else f"{stream} {n}")
        # at half the asked rate at least, one message at least for a slow stream
        if n < max(1, math.floor(0.5 * hz * window_s)):
            slow.append(stream)
    detail = f"came/asked Hz over {window_s:.1f} s: {', '.join(came)}"
    if regrouped:  # SET_MESSAGE_INTERVAL refused, the group asked for instead
        detail += f"; by REQUEST_DATA_STREAM: {', '.join(regrouped)}"
    if refused:
        detail += f"; refused: {', '.join(refused)}"
    if slow or refused:
        lead = f"slow or missing: {', '.join(slow)}; " if slow else ""
        return Check(name, Status.WARN, lead + detail)
    return ok(name, detail)


# --- what the vehicle reports --------------------------------------------------------------------


def check_autopilot(t: Telemetry) -> Check:
    name = "autopilot"
    if t.flavour is Flavour.GENERIC:
        return fail(name, "not an ArduPilot or PX4 autopilot (HEARTBEAT.autopilot)")
    kind = vehicle_type_name(t.vehicle_type) if t.vehicle_type in MULTIROTOR_TYPES else None
    label = f"{strategy_for(t.flavour).display_name}, " + (kind or f"MAV_TYPE {t.vehicle_type}")
    if t.armed:
        return fail(name, f"{label}: already armed (mode {t.mode or '?'}); land and disarm first")
    if kind is None and t.vehicle_type not in VTOL_TYPES:
        return fail(name, f"{label}: not a vehicle that hovers; the relays hold station")
    detail = f"{label}, {t.mode or '?'}, disarmed"
    if kind is None:
        return Check(name, Status.WARN, detail + " (a VTOL: it must fly as a multirotor)")
    return ok(name, detail)


def check_gps(t: Telemetry) -> Check:
    name = "gps"
    if t.gps is None:
        return fail(name, "no GPS_RAW_INT heard")
    fix = f"fix {gps_fix_name(t.gps.fix_type)}"
    sats = "?" if t.gps.satellites is None else str(t.gps.satellites)
    detail = f"{fix}, {sats} satellites" + (
        "" if t.gps.eph_m is None else f", eph {t.gps.eph_m:.2f}"
    )
    if not t.gps.has_3d_fix:
        return fail(name, f"no 3D fix: {detail}")
    return ok(name, detail)


def check_battery(t: Telemetry, reserve_pct: float) -> Check:
    name = "battery"
    if t.battery is None or t.battery.remaining_pct is None:
        return fail(name, "charge unknown (SYS_STATUS battery_remaining)")
    pct = t.battery.remaining_pct
    volts = "" if t.battery.voltage_v is None else f", {t.battery.voltage_v:.1f} V"
    if pct <= reserve_pct:
        return fail(name, f"{pct} % is not above the mission's reserve of {reserve_pct:g} % "
                    f"(uav.battery_reserve_pct){volts}")  # fmt: skip
    return ok(name, f"{pct} % (reserve {reserve_pct:g} %){volts}")


SENSOR_NAMES: Mapping[int, str] = {
    0x1: "3D_GYRO", 0x2: "3D_ACCEL", 0x4: "3D_MAG", 0x8: "ABSOLUTE_PRESSURE",
    0x10: "DIFFERENTIAL_PRESSURE", 0x20: "GPS", 0x40: "OPTICAL_FLOW", 0x80: "VISION_POSITION",
    0x100: "LASER_POSITION", 0x200: "EXTERNAL_GROUND_TRUTH", 0x400: "ANGULAR_RATE_CONTROL",
    0x800: "ATTITUDE_STABILIZATION", 0x1000: "YAW_POSITION", 0x2000: "Z_ALTITUDE_CONTROL",
    0x4000: "XY_POSITION_CONTROL", 0x8000: "MOTOR_OUTPUTS", 0x10000: "RC_RECEIVER",
    0x20000: "3D_GYRO2", 0x40000: "3D_ACCEL2", 0x80000: "3D_MAG2", 0x100000: "GEOFENCE",
    0x200000: "AHRS", 0x400000: "TERRAIN", 0x800000: "REVERSE_MOTOR", 0x1000000: "LOGGING",
    0x2000000: "BATTERY", 0x4000000: "PROXIMITY", 0x8000000: "SATCOM", 0x10000000: "PREARM_CHECK",
    0x20000000: "OBSTACLE_AVOIDANCE", 0x40000000: "PROPULSION", 0x80000000: "EXTENSION_USED",
}  # fmt: skip
# rows of their own
_OWN_ROWS = SENSOR_GPS | SENSOR_BATTERY | SENSOR_GEOFENCE
# a GCS-flown mission does without these: a warning, not a refusal
_NOT_NEEDED = 0x10000 | 0x400000 | 0x1000000  # RC_RECEIVER, TERRAIN, LOGGING


def sensor_names(bits: int) -> list[str]:
    return [name for bit, name in SENSOR_NAMES.items() if bits & bit]


def check_health(t: Telemetry) -> Check:
    name = "health"
    h = t.health
    if h is None:
        return fail(name, "no SYS_STATUS heard")
    failing = h.failing & ~_OWN_ROWS
    hard = failing & ~_NOT_NEEDED
    if hard:
        hint = f"; the vehicle said: {t.status_text!r}" if t.status_text else ""
        return fail(name, f"unhealthy: {', '.join(sensor_names(hard))}{hint}")
    prearm = "PREARM_CHECK passed" if h.present & SENSOR_PREARM_CHECK else "no PREARM_CHECK bit"
    if failing:
        return Check(name, Status.WARN, f"unhealthy but not needed: "
                     f"{', '.join(sensor_names(failing))}; {prearm}")  # fmt: skip
    return ok(name, f"every enabled sensor healthy; {prearm}")


def check_home(t: Telemetry) -> Check:
    name = "home"
    if t.home is None:
        return fail(name, "no HOME_POSITION (an autopilot sets home at its GPS lock)")
    h = t.home
    return ok(name, f"{h.lat_deg:.7f}, {h.lon_deg:.7f}, {h.alt_amsl_m:.1f} m AMSL")


# --- terrain -------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class TerrainOffset:
    home_amsl_m: float
    dem_amsl_m: float
    x_m: float
    y_m: float
    inside_dem: bool

    @property
    def offset_m(self) -> float:
        """Home above the DEM under it (positive: the vehicle thinks it stands higher)."""
        return self.home_amsl_m - self.dem_amsl_m


def terrain_offset(home: HomePosition, mission: Mission, origin: GeoOrigin) -> TerrainOffset:
    x, y, _ = geodetic_to_mission(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin)
    xf, yf = float(x), float(y)
    terrain = mission.terrain
    dem = origin.alt_m + terrain.height_at_point(xf, yf)
    return TerrainOffset(home.alt_amsl_m, dem, xf, yf, bool(terrain.contains(xf, yf)))


def check_terrain(
    home: HomePosition | None,
    mission: Mission,
    origin: GeoOrigin,
    params: PreflightParams,
    *,
    anchored_here: bool = False,
) -> Check:
    name = "terrain"
    if home is None:
        return fail(name, "no home to compare with the DEM")
    t = terrain_offset(home, mission, origin)
    if not t.inside_dem:
        return fail(name, f"home is outside the mission's DEM (at x {t.x_m:.0f} m, "
                    f"y {t.y_m:.0f} m of the mission frame)")  # fmt: skip
    detail = (f"home {t.home_amsl_m:.1f} m AMSL, DEM {t.dem_amsl_m:.1f} m, offset "
              f"{round(t.offset_m, 1) + 0.0:+.1f} m")  # no "-0.0"  # fmt: skip
    if anchored_here:
        detail += " (the mission frame is anchored on this home)"
    off = abs(t.offset_m)
    if off > params.terrain_refuse_m:
        return fail(name, f"{detail}: beyond {params.terrain_refuse_m:g} m; setpoints are DEM + "
                    "AGL in AMSL, so this vehicle would fly that much off its height")  # fmt: skip
    if off > params.terrain_warn_m:
        return Check(name, Status.WARN, f"{detail} (past {params.terrain_warn_m:g} m)")
    return ok(name, detail)


# --- failsafes -----------------------------------------------------------------------------------
ParamValues = Mapping[str, float | int | None]  # None: could not be read


def check_failsafe(flavour: Flavour, values: ParamValues, params: PreflightParams) -> Check:
    name = "failsafe"
    strategy = strategy_for(flavour)
    wanted = strategy.failsafe_params
    if not wanted:
        return fail(name, "no failsafe parameters known for this autopilot")
    read = {p: values.get(p) for p in wanted}
    unread = [p for p, x in read.items() if x is None]
    if unread:
        return fail(name, f"cannot read {', '.join(unread)}")
    v = {p: float(x) for p, x in read.items() if x is not None}
    problem = strategy.failsafe_problem(v, params.gcs_sysid)
    if problem is not None:
        return fail(name, problem)
    summary = strategy.failsafe_summary(v)
    outcome = strategy.gcs_loss_outcome(v)
    if outcome is None:
        return Check(name, Status.WARN, f"{summary} (what a relay does on GCS loss is unknown)")
    detail = f"on GCS loss this vehicle will: {outcome.words} ({summary})"
    if outcome.lands_in_place and not params.landing_in_place_accepted:
        return fail(name, f"{detail}: a relay would come down over the disaster area; "
                          f"choose a return, or accept it (--accept-landing-in-place)")  # fmt: skip
    return ok(name, detail)


# --- geofence ------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class MissionFence:
    """A circle around the mission area and the altitude it must stay under.

    The circle holds every point within R_C of the segment from the base station to the
    destination (the chain's nodes lie within R_C of each other, from one to the other);
    the ceiling is the band's top over the highest ground in it (``top_amsl_m``).
    """

    center_m: tuple[float, float]
    center_lat_deg: float
    center_lon_deg: float
    radius_m: float
    top_amsl_m: float


def mission_fence(mission: Mission, origin: GeoOrigin) -> MissionFence:
    base, target = mission.base_m, mission.target_m
    cx, cy = (float(base[0] + target[0]) / 2, float(base[1] + target[1]) / 2)
    half = math.hypot(float(target[0] - base[0]), float(target[1] - base[1])) / 2
    radius = half + mission.uav.comm_range
    ground = _highest_ground(mission, cx, cy, radius)
    top = max(origin.alt_m + ground + mission.uav.max_agl_m,
              origin.alt_m + float(base[2]), origin.alt_m + float(target[2]))  # fmt: skip
    lat, lon, _ = mission_to_geodetic(cx, cy, 0.0, origin)
    return MissionFence((cx, cy), float(lat), float(lon), radius, top)


def _highest_ground(mission: Mission, cx: float, cy: float, radius_m: float) -> float:
    """The highest DEM height (mission frame) within the circle, where the DEM covers it."""
    t = mission.terrain
    rows, cols = t.shape
    j0 = max(0, math.floor((cx - radius_m - t.x0_m) / t.dx_m))
    j1 = min(cols - 1, math.ceil((cx + radius_m - t.x0_m) / t.dx_m))
    i0 = max(0, math.floor((cy - radius_m - t.y0_m) / t.dy_m))
    i1 = min(rows - 1, math.ceil((cy + radius_m - t.y0_m) / t.dy_m))
    if j0 > j1 or i0 > i1:
        return t.height_at_point(cx, cy)
    xs = t.x0_m + np.arange(j0, j1 + 1) * t.dx_m
    ys = t.y0_m + np.arange(i0, i1 + 1) * t.dy_m
    inside = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2 <= radius_m**2
    block = t.heights_m[i0 : i1 + 1, j0 : j1 + 1]
    # the cell nearest the centre always counts (a circle smaller than one cell)
    return float(block[inside].max()) if inside.any() else t.height_at_point(cx, cy)


@dataclass(frozen=True, slots=True)
class VehicleFence:
    """The mission's fence as one vehicle's parameters see it (everything from its home)."""

    home_distance_m: float  # home to the circle's centre
    ceiling_m: float  # above home: FENCE_ALT_MAX / GF_MAX_VER_DIST
    reach_m: float  # from home, the whole circle: FENCE_RADIUS / GF_MAX_HOR_DIST
    settings: tuple[tuple[str, float], ...]  # parameters to set, in order (enable last)

    def home_inside(self, fence: MissionFence) -> bool:
        return self.home_distance_m < fence.radius_m


def vehicle_fence(
    fence: MissionFence,
    home: HomePosition,
    origin: GeoOrigin,
    flavour: Flavour,
    params: PreflightParams,
    *,
    read: Mapping[str, float | int] | None = None,
) -> VehicleFence:
    """``read``: the values of the strategy's ``fence_reads``."""
    x, y, _ = geodetic_to_mission(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin)
    dist = math.hypot(float(x) - fence.center_m[0], float(y) - fence.center_m[1])
    ceiling = float(math.ceil(fence.top_amsl_m + params.fence_margin_m - home.alt_amsl_m))
    reach = float(math.ceil(dist + fence.radius_m + params.fence_margin_m))
    settings = strategy_for(flavour).fence_settings(ceiling, reach, read or {})
    return VehicleFence(dist, ceiling, reach, settings)


def check_fence_action(flavour: Flavour, action: float | int | None) -> Check | None:
    """A refusal if the breach action does nothing (or drops the vehicle); None if it acts."""
    name = "geofence"
    strategy = strategy_for(flavour)
    param = strategy.fence_action_param
    if param is None:
        return fail(name, "no fence parameters known for this autopilot")
    if action is None:
        return fail(name, f"cannot read {param}")
    problem = strategy.fence_action_problem(action)
    return None if problem is None else fail(name, problem)


def fence_done(
    flavour: Flavour,
    fence: MissionFence,
    vf: VehicleFence,
    action: float | int,
    changed: Iterable[tuple[str, float | int | None, float | int]],
) -> Check:
    """The geofence row once the fence is up and its parameters hold."""
    strategy = strategy_for(flavour)
    sets = ", ".join(
        f"{p} {_fmt(old)}->{_fmt(new)}" if old != new else f"{p} {_fmt(new)}"
        for p, old, new in changed
    )
    return ok("geofence", f"circle r {fence.radius_m:.0f} m at {fence.center_lat_deg:.6f}, "
              f"{fence.center_lon_deg:.6f} uploaded (home {vf.home_distance_m:.0f} m from its "
              f"centre); {sets}; {strategy.fence_action_param} "
              f"{strategy.fence_action_name(action)}")  # fmt: skip


def _fmt(value: float | int | None) -> str:
    return "?" if value is None else f"{value:g}"


# --- the table -----------------------------------------------------------------------------------
def render_table(reports: Sequence[VehicleReport]) -> str:
    """One line per vehicle and check: ``sysid  check  result  detail``."""
    lines = [f"{'sysid':>5}  {'check':<9}  {'result':<6}  detail"]
    for r in reports:
        for c in r.checks:
            lines.append(f"{r.sysid:>5}  {c.name:<9}  {c.status.value:<6}  {c.detail}")
    return "\n".join(lines)


def refusal(reports: Sequence[VehicleReport]) -> str | None:
    """One line naming the first failed check (vehicles by sysid, checks in order), or None."""
    failed = [(r.sysid, c) for r in sorted(reports, key=lambda r: r.sysid) for c in r.failures
              if c.status is Status.FAIL]  # fmt: skip
    if not failed:
        skipped = [(r.sysid, c) for r in reports for c in r.failures]
        if not skipped:
            return None
        failed = skipped
    sysid, first = failed[0]
    more = len(failed) - 1
    tail = (
        f" (and {more} more failed check{'s' if more > 1 else ''}: see the table)" if more else ""
    )
    return f"pre-flight check failed: sysid {sysid}: {first.name}: {first.detail}{tail}"
