"""The pre-flight checks of ``skyrelay gcs --real`` as pure functions: what passes, what is
refused and how the refusal reads; the mission's geofence and each vehicle's share of it."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from ground_station.links import (
    SENSOR_AHRS,
    SENSOR_BATTERY,
    SENSOR_GPS,
    SENSOR_PREARM_CHECK,
    Battery,
    Flavour,
    GpsInfo,
    HomePosition,
    LandedState,
    LinkStats,
    SensorHealth,
    Telemetry,
)
from ground_station.preflight.checks import (
    CHECKS,
    Check,
    Liveness,
    PreflightParams,
    Status,
    VehicleReport,
    check_autopilot,
    check_battery,
    check_failsafe,
    check_fence_action,
    check_gps,
    check_health,
    check_home,
    check_link,
    check_streams,
    check_terrain,
    mission_fence,
    refusal,
    render_table,
    terrain_offset,
    vehicle_fence,
)
from planner import Mission, geodetic_to_mission, load_mission, mission_to_geodetic

MISSIONS = Path(__file__).resolve().parents[2] / "missions"

P = PreflightParams()
ALL = 0x3FFFFFF | SENSOR_PREARM_CHECK


def telemetry(**changes: object) -> Telemetry:
    base = Telemetry(
        sysid=1, flavour=Flavour.PX4, vehicle_type=2, armed=False, mode="AUTO.LOITER",
        custom_mode=0, base_mode=0, system_status=3, position=None, velocity_ned_mps=None,
        heading_deg=None, landed_state=LandedState.ON_GROUND,
        battery=Battery(16.8, 0.0, 95), gps=GpsInfo(3, 12, 0.8, 1.2),
        health=SensorHealth(ALL, ALL, ALL), home=HomePosition(47.0, 8.0, 500.0),
        heartbeat_age_s=0.4, link=LinkStats(received=100), status_text=None,
        time_boot_ms=10_000, capabilities=0x4000,
    )  # fmt: skip
    return dataclasses.replace(base, **changes)


def live(**changes: object) -> Liveness:
    base = Liveness(heartbeat_age_s=0.5, boot_first_ms=1000, boot_last_ms=3000, watched_s=2.0,
                    packets=40, answer_error=None)  # fmt: skip
    return dataclasses.replace(base, **changes)


# --- link ----------------------------------------------------------------------------------------
def test_a_live_vehicle_passes_the_link_check() -> None:
    c = check_link(live(), P)
    assert c.status is Status.OK
    assert "1.00x our clock" in c.detail


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"heartbeat_age_s": None}, "no HEARTBEAT"),
        ({"heartbeat_age_s": 7.5}, "HEARTBEAT 7.5 s old (stale past 3 s)"),
        ({"packets": 0}, "frozen"),
        ({"boot_first_ms": None, "boot_last_ms": None, "watched_s": 0.0}, "did not advance"),
        ({"boot_last_ms": 500}, "a replayed or rebooted stream"),
        ({"boot_last_ms": 11_000}, "ran 5.00x our clock"),  # a recording at 5x
        ({"boot_last_ms": 1_400}, "ran 0.20x our clock"),
        ({"answer_error": "no COMMAND_ACK"}, "no answer to our request (no COMMAND_ACK)"),
    ],
)
def test_a_stale_frozen_or_replayed_stream_fails_the_link_check(
    changes: dict[str, object], says: str
) -> None:
    c = check_link(live(**changes), P)
    assert c.status is Status.FAIL
    assert says in c.detail


# --- what the vehicle reports --------------------------------------------------------------------
RATES = {"GLOBAL_POSITION_INT": 10.0, "SYS_STATUS": 1.0, "BATTERY_STATUS": 0.5,
         "LOCAL_POSITION_NED": 0.0}  # fmt: skip
ASKED: dict[str, str | None] = dict.fromkeys(RATES)


def test_streams_that_came_at_the_rates_asked_for_pass() -> None:
    heard = {"GLOBAL_POSITION_INT": 40, "SYS_STATUS": 4, "BATTERY_STATUS": 2, "HEARTBEAT": 4}
    c = check_streams(RATES, ASKED, heard, 4.0)
    assert c.status is Status.OK
    assert c.detail == ("came/asked Hz over 4.0 s: GLOBAL_POSITION_INT 10.0/10, "
                        "SYS_STATUS 1.0/1, BATTERY_STATUS 0.5/0.5")  # fmt: skip


def test_streams_asked_by_their_data_stream_group_pass_when_they_come() -> None:
    heard = {"GLOBAL_POSITION_INT": 40, "SYS_STATUS": 4, "BATTERY_STATUS": 2}
    asked = {**ASKED, "GLOBAL_POSITION_INT": "REQUEST_DATA_STREAM 6",
             "SYS_STATUS": "REQUEST_DATA_STREAM 2"}  # fmt: skip
    c = check_streams(RATES, asked, heard, 4.0)
    assert c.status is Status.OK
    assert c.detail.endswith("; by REQUEST_DATA_STREAM: GLOBAL_POSITION_INT (6), SYS_STATUS (2)")
    slow = check_streams(RATES, asked, {**heard, "GLOBAL_POSITION_INT": 3}, 4.0)
    assert slow.status is Status.WARN
    assert slow.detail.startswith("slow or missing: GLOBAL_POSITION_INT; ")


@pytest.mark.parametrize(
    ("heard", "asked", "says"),
    [
        # under half the rate asked for, and a slow stream that never came
        ({"GLOBAL_POSITION_INT": 19, "SYS_STATUS": 4}, ASKED,
         "slow or missing: GLOBAL_POSITION_INT, BATTERY_STATUS; "),
        # refused by the vehicle: named with its result, whatever then came
        ({"GLOBAL_POSITION_INT": 40, "SYS_STATUS": 4, "BATTERY_STATUS": 2},
         {**ASKED, "BATTERY_STATUS": "UNSUPPORTED"}, "; refused: BATTERY_STATUS (UNSUPPORTED)"),
        ({}, {}, "not asked: the vehicle did not answer"),
    ],
)  # fmt: skip
def test_streams_that_did_not_come_are_a_warning(
    heard: dict[str, int], asked: dict[str, str | None], says: str
) -> None:
    c = check_streams(RATES, asked, heard, 4.0)
    assert c.status is Status.WARN
    assert c.passed  # the checks that read the streams fail on their own
    assert says in c.detail, c.detail


def test_a_ready_vehicle_passes_every_telemetry_check() -> None:
    t = telemetry()
    for check in (check_autopilot(t), check_gps(t), check_battery(t, 30), check_health(t),
                  check_home(t)):  # fmt: skip
        assert check.status is Status.OK, check


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"flavour": Flavour.GENERIC}, "not an ArduPilot or PX4 autopilot"),
        ({"armed": True}, "already armed"),
        ({"vehicle_type": 1}, "not a vehicle that hovers"),
    ],
)
def test_autopilot_refusals(changes: dict[str, object], says: str) -> None:
    c = check_autopilot(telemetry(**changes))
    assert c.status is Status.FAIL
    assert says in c.detail


def test_the_autopilot_row_names_the_firmware_and_a_vtol_is_a_warning() -> None:
    assert check_autopilot(telemetry(flavour=Flavour.ARDUPILOT, mode="GUIDED")).detail == (
        "ArduPilot, quadrotor, GUIDED, disarmed"
    )
    assert check_autopilot(telemetry(vehicle_type=20)).status is Status.WARN


@pytest.mark.parametrize(
    ("gps", "passes"),
    [(None, False), (GpsInfo(1, 0, None, None), False), (GpsInfo(2, 5, 2.0, None), False),
     (GpsInfo(3, 9, 1.1, 2.0), True), (GpsInfo(6, 20, 0.5, 0.7), True)],
)  # fmt: skip
def test_gps_needs_a_3d_fix(gps: GpsInfo | None, passes: bool) -> None:
    c = check_gps(telemetry(gps=gps))
    assert c.passed is passes, c


@pytest.mark.parametrize(
    ("battery", "passes"),
    [(None, False), (Battery(16.0, None, None), False), (Battery(13.6, 1.0, 10), False),
     (Battery(15.0, 1.0, 30), False), (Battery(15.0, 1.0, 31), True)],
)  # fmt: skip
def test_battery_must_be_above_the_reserve(battery: Battery | None, passes: bool) -> None:
    c = check_battery(telemetry(battery=battery), 30.0)
    assert c.passed is passes, c
    if battery is not None and battery.remaining_pct == 10:
        assert c.detail.startswith("10 % is not above the mission's reserve of 30 %")


def test_health_names_the_failing_sensors_and_leaves_gps_and_battery_to_their_rows() -> None:
    bad = telemetry(health=SensorHealth(ALL, ALL, ALL & ~(SENSOR_AHRS | SENSOR_PREARM_CHECK)),
                    status_text="PreArm: EKF attitude is bad")  # fmt: skip
    c = check_health(bad)
    assert c.status is Status.FAIL
    assert (
        c.detail == "unhealthy: AHRS, PREARM_CHECK; the vehicle said: 'PreArm: EKF attitude is bad'"
    )
    own_rows = telemetry(health=SensorHealth(ALL, ALL, ALL & ~(SENSOR_GPS | SENSOR_BATTERY)))
    assert check_health(own_rows).status is Status.OK
    rc_missing = telemetry(health=SensorHealth(ALL, ALL, ALL & ~0x10000))
    assert check_health(rc_missing).status is Status.WARN
    not_enabled = telemetry(health=SensorHealth(ALL, ALL & ~SENSOR_AHRS, ALL & ~SENSOR_AHRS))
    assert check_health(not_enabled).status is Status.OK
    assert check_health(telemetry(health=None)).detail == "no SYS_STATUS heard"


def test_home_must_be_known() -> None:
    assert check_home(telemetry(home=None)).status is Status.FAIL


# --- terrain -------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo() -> Mission:
    return load_mission(MISSIONS / "demo.toml")


def _home_at(mission: Mission, x_m: float, y_m: float, above_dem_m: float) -> HomePosition:
    origin = mission.origin
    assert origin is not None
    z = mission.terrain.height_at_point(x_m, y_m) + above_dem_m
    lat, lon, alt = mission_to_geodetic(x_m, y_m, z, origin)
    return HomePosition(float(lat), float(lon), float(alt))


@pytest.mark.parametrize(("above_m", "status"), [(0.0, Status.OK), (-9.0, Status.OK),
                         (15.0, Status.WARN), (-45.0, Status.FAIL)])  # fmt: skip
def test_the_terrain_offset_is_shown_and_judged(
    demo: Mission, above_m: float, status: Status
) -> None:
    assert demo.origin is not None
    home = _home_at(demo, 16400.0, 3300.0, above_m)
    t = terrain_offset(home, demo, demo.origin)
    assert t.offset_m == pytest.approx(above_m, abs=1e-6)
    c = check_terrain(home, demo, demo.origin, P)
    assert c.status is status, c
    assert f"offset {above_m:+.1f} m" in c.detail
    assert f"home {home.alt_amsl_m:.1f} m AMSL, DEM {t.dem_amsl_m:.1f} m" in c.detail


def test_a_home_outside_the_dem_fails_the_terrain_check(demo: Mission) -> None:
    assert demo.origin is not None
    c = check_terrain(HomePosition(49.257, -123.243, 80.0), demo, demo.origin, P)
    assert c.status is Status.FAIL
    assert "outside the mission's DEM" in c.detail


# --- failsafes -----------------------------------------------------------------------------------
PX4_OK = {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 10, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0,
          "RTL_RETURN_ALT": 60.0}  # fmt: skip
AP_OK = {"FS_GCS_ENABLE": 1, "SYSID_MYGCS": 255, "FS_OPTIONS": 16, "FS_GCS_TIMEOUT": 5.0,
         "RTL_ALT": 1500}  # fmt: skip


def test_failsafes_that_act_pass_and_say_what_a_relay_will_do() -> None:
    assert check_failsafe(Flavour.PX4, PX4_OK, P).detail == (
        "on GCS loss this vehicle will: return at 60 m after 10 s (NAV_DLL_ACT 2 (Return) "
        "after COM_DL_LOSS_T 10 s; COM_OBL_RC_ACT 0 (Position) after COM_OF_LOSS_T 1 s)"
    )
    assert check_failsafe(Flavour.ARDUPILOT, AP_OK, P).detail == (
        "on GCS loss this vehicle will: RTL at 15 m after 5 s (FS_GCS_ENABLE 1 (RTL), "
        "SYSID_MYGCS 255, FS_OPTIONS 16)"
    )
    hold = check_failsafe(Flavour.PX4, {**PX4_OK, "NAV_DLL_ACT": 1}, P)
    assert hold.passed
    assert hold.detail.startswith("on GCS loss this vehicle will: hold where it is after 10 s")
    here = check_failsafe(Flavour.ARDUPILOT, {**AP_OK, "RTL_ALT": 0}, P)
    assert "RTL at its altitude after 5 s" in here.detail


@pytest.mark.parametrize(
    ("flavour", "values", "words"),
    [
        (Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": 5}, "land where it is after 5 s"),
        (Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": 4}, "SmartRTL back along its path, else "
                                                           "land where it is"),
        (Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": 7}, "brake, then LOITER: without RC it "
                                                           "sinks"),
        (Flavour.PX4, {**PX4_OK, "NAV_DLL_ACT": 3}, "land where it is after 10 s"),
    ],
)  # fmt: skip
def test_a_failsafe_that_lands_a_relay_in_place_is_refused_unless_accepted(
    flavour: Flavour, values: dict[str, float], words: str
) -> None:
    refused = check_failsafe(flavour, values, P)
    assert refused.status is Status.FAIL
    assert refused.detail.startswith(f"on GCS loss this vehicle will: {words}")
    assert "over the disaster area" in refused.detail
    assert "--accept-landing-in-place" in refused.detail
    accepting = dataclasses.replace(P, landing_in_place_accepted=True)
    accepted = check_failsafe(flavour, values, accepting)
    assert accepted.status is Status.OK
    assert accepted.detail.startswith(f"on GCS loss this vehicle will: {words}")


def test_an_unknown_failsafe_action_is_a_warning() -> None:
    c = check_failsafe(Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": 42}, P)
    assert c.status is Status.WARN
    assert "unknown" in c.detail


@pytest.mark.parametrize(
    ("flavour", "values", "says"),
    [
        (Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": 0}, "FS_GCS_ENABLE 0: a lost link does"),
        (Flavour.ARDUPILOT, {**AP_OK, "SYSID_MYGCS": 245}, "SYSID_MYGCS 245: the GCS failsafe"),
        (Flavour.ARDUPILOT, {**AP_OK, "FS_GCS_ENABLE": None}, "cannot read FS_GCS_ENABLE"),
        (Flavour.PX4, {**PX4_OK, "NAV_DLL_ACT": 0}, "NAV_DLL_ACT 0: a lost link does nothing"),
        (Flavour.PX4, {**PX4_OK, "NAV_DLL_ACT": 6}, "NAV_DLL_ACT 6 (Disarm) would drop"),
        (Flavour.PX4, {**PX4_OK, "COM_OBL_RC_ACT": 6}, "COM_OBL_RC_ACT 6 (Terminate) would drop"),
        (Flavour.PX4, {**PX4_OK, "COM_DL_LOSS_T": 0}, "COM_DL_LOSS_T 0 s: must be positive"),
        (Flavour.PX4, {"NAV_DLL_ACT": 2}, "cannot read COM_DL_LOSS_T, COM_OF_LOSS_T, COM_OBL"),
        (Flavour.GENERIC, {}, "no failsafe parameters known"),
    ],
)  # fmt: skip
def test_failsafes_that_do_nothing_or_cannot_be_read_fail(
    flavour: Flavour, values: dict[str, float | None], says: str
) -> None:
    c = check_failsafe(flavour, values, P)
    assert c.status is Status.FAIL
    assert says in c.detail


@pytest.mark.parametrize(
    ("flavour", "action", "passes"),
    [(Flavour.ARDUPILOT, 0, False), (Flavour.ARDUPILOT, 1, True), (Flavour.PX4, 0, False),
     (Flavour.PX4, 1, False), (Flavour.PX4, 2, True), (Flavour.PX4, 3, True),
     (Flavour.PX4, 4, False), (Flavour.PX4, None, False)],
)  # fmt: skip
def test_a_fence_breach_must_do_something(
    flavour: Flavour, action: int | None, passes: bool
) -> None:
    assert (check_fence_action(flavour, action) is None) is passes


# --- geofence ------------------------------------------------------------------------------------
def test_the_mission_fence_holds_every_point_within_r_c_of_the_mission(demo: Mission) -> None:
    assert demo.origin is not None
    f = mission_fence(demo, demo.origin)
    base, target = demo.base_m, demo.target_m
    rc = demo.uav.comm_range
    cx, cy = f.center_m
    assert math.hypot(base[0] - cx, base[1] - cy) + rc == pytest.approx(f.radius_m)
    assert math.hypot(target[0] - cx, target[1] - cy) + rc == pytest.approx(f.radius_m)
    x, y, _ = geodetic_to_mission(f.center_lat_deg, f.center_lon_deg, 0.0, demo.origin)
    assert (float(x), float(y)) == pytest.approx(f.center_m, abs=1e-6)
    # the ceiling: the band's top over the highest ground under the circle, not less
    t = demo.terrain
    xs = t.x0_m + t.dx_m * np.arange(t.shape[1])
    ys = t.y0_m + t.dy_m * np.arange(t.shape[0])
    inside = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2 <= f.radius_m**2
    highest = float(t.heights_m[inside].max())
    assert f.top_amsl_m == pytest.approx(demo.origin.alt_m + highest + demo.uav.max_agl_m)


def test_each_vehicle_gets_the_fence_from_its_own_home(demo: Mission) -> None:
    assert demo.origin is not None
    f = mission_fence(demo, demo.origin)
    home = _home_at(demo, 16400.0, 3300.0, 0.0)
    ap = vehicle_fence(f, home, demo.origin, Flavour.ARDUPILOT, P, read={"FENCE_TYPE": 2})
    assert ap.home_inside(f)
    assert ap.ceiling_m == math.ceil(f.top_amsl_m + P.fence_margin_m - home.alt_amsl_m)
    assert ap.reach_m == math.ceil(ap.home_distance_m + f.radius_m + P.fence_margin_m)
    # the ceiling and reach first, the fence enabled last; the home circle bit is kept
    assert [p for p, _ in ap.settings] == ["FENCE_ALT_MAX", "FENCE_RADIUS", "FENCE_TYPE",
                                           "FENCE_ENABLE"]  # fmt: skip
    assert dict(ap.settings)["FENCE_TYPE"] == 0b111
    assert dict(ap.settings)["FENCE_ENABLE"] == 1
    px4 = vehicle_fence(f, home, demo.origin, Flavour.PX4, P)
    assert dict(px4.settings) == {"GF_MAX_VER_DIST": ap.ceiling_m, "GF_MAX_HOR_DIST": ap.reach_m}
    far = _home_at(demo, 16400.0 - 1000.0, 3300.0, 0.0)
    assert not vehicle_fence(f, far, demo.origin, Flavour.PX4, P).home_inside(f)


# --- the table and the refusal -------------------------------------------------------------------
def test_the_refusal_names_the_first_failed_check_of_the_lowest_sysid() -> None:
    good = tuple(Check(n, Status.OK, "fine") for n in CHECKS)
    bad = list(good)
    bad[2] = Check("gps", Status.FAIL, "no 3D fix: no fix, 0 satellites")
    bad[5] = Check("home", Status.FAIL, "no HOME_POSITION")
    bad[8] = Check("geofence", Status.SKIP, "not tried: gps, home failed")
    reports = [VehicleReport(3, tuple(bad)), VehicleReport(1, good), VehicleReport(2, good)]
    assert refusal(reports) == (
        "pre-flight check failed: sysid 3: gps: no 3D fix: no fix, 0 satellites "
        "(and 1 more failed check: see the table)"
    )
    assert refusal([VehicleReport(1, good)]) is None
    table = render_table(reports).splitlines()
    assert table[0].split() == ["sysid", "check", "result", "detail"]
    assert len(table) == 1 + 3 * len(CHECKS)
    assert table[3].split(maxsplit=3) == ["3", "gps", "FAIL", "no 3D fix: no fix, 0 satellites"]


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="battery_reserve_pct must be below 100"):
        PreflightParams(battery_reserve_pct=100)
    with pytest.raises(ValueError, match="terrain_refuse_m"):
        PreflightParams(terrain_warn_m=20, terrain_refuse_m=10)
    with pytest.raises(ValueError, match="name must be one of"):
        Check("radar", Status.OK, "")
