"""The executor's pure parts: frames and origins, carrots, stations, losses, the recorder,
event payloads and the tlog's setpoint check."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support.tlog_check import check_tlog

from ground_station.executor import (
    FleetVehicle,
    LiveRecorder,
    ObserveParams,
    Target,
    assign_uav_ids,
    carrot,
    origin_for,
    to_global,
)
from ground_station.executor.events import live_event, planner_event
from ground_station.executor.observe import observe
from ground_station.executor.setpoints import STATION_MARGIN_M, stations, within_limits
from ground_station.links import (
    Flavour,
    GlobalPosition,
    HomePosition,
    LandedState,
    LinkStats,
    Telemetry,
)
from ground_station.links.codec import mavlink
from ground_station.links.flavour import SpeedLimits
from ground_station.tlog import TlogWriter
from planner import GeoOrigin, Mission, geodetic_to_mission, load_mission, mission_to_geodetic
from planner.deployment import config_from_mission, initial_state
from planner.deployment_types import Event, EventKind
from planner.geo import LocalFrame

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
ORIGIN = GeoOrigin(36.4462, -84.4137, 12.5)
FRAME = LocalFrame(ORIGIN)


@pytest.fixture(scope="module")
def demo() -> Mission:
    return load_mission(MISSIONS / "demo.toml")


# --- origin ---------------------------------------------------------------------------------
def test_the_missions_own_origin_wins(demo: Mission) -> None:
    assert origin_for(demo, HomePosition(10.0, 20.0, 30.0)) == demo.origin


def test_without_an_origin_the_first_home_is_the_base_station(demo: Mission) -> None:
    frameless = dataclasses.replace(demo, origin=None)
    home = HomePosition(47.397742, 8.545594, 488.0)
    origin = origin_for(frameless, home)
    x, y, z = geodetic_to_mission(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin)
    base = demo.base_m
    assert float(x) == pytest.approx(base[0], abs=1e-3)
    assert float(y) == pytest.approx(base[1], abs=1e-3)
    # the home is on the ground at the base station
    assert float(z) == pytest.approx(demo.terrain.height_at_point(base[0], base[1]), abs=1e-6)


# --- setpoints ------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-3000, 3000),
    y=st.floats(-3000, 3000),
    z=st.floats(0, 3000),
    ve=st.floats(-15, 15),
    vn=st.floats(-15, 15),
    vu=st.floats(-3, 3),
)
def test_carrot_setpoints_are_amsl_with_ned_feed_forward(  # noqa: PLR0917 (hypothesis)
    x: float, y: float, z: float, ve: float, vn: float, vu: float
) -> None:
    c = carrot(np.array([x, y, z]), np.array([ve, vn, vu]), 0.1)
    sp = to_global([dataclasses.replace(c, sysid=7)], FRAME)[0]
    assert sp.sysid == 7
    assert sp.alt_amsl_m == pytest.approx(z + 0.1 * vu + ORIGIN.alt_m)
    assert sp.velocity_ned_mps == pytest.approx((vn, ve, -vu))
    back = geodetic_to_mission(sp.lat_deg, sp.lon_deg, sp.alt_amsl_m, ORIGIN)
    assert np.allclose(np.array(back, dtype=float), [x + 0.1 * ve, y + 0.1 * vn, z + 0.1 * vu],
                       atol=1e-6)  # fmt: skip


def test_a_hold_target_has_no_feed_forward() -> None:
    sp = to_global([Target(3, np.array([10.0, 20.0, 300.0]))], FRAME)[0]
    assert sp.velocity_ned_mps is None
    lat, lon, alt = mission_to_geodetic(10.0, 20.0, 300.0, ORIGIN)
    assert (sp.lat_deg, sp.lon_deg, sp.alt_amsl_m) == pytest.approx(
        (float(lat), float(lon), float(alt))
    )


def test_a_non_finite_target_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="sysid 4"):
        to_global([Target(4, np.array([math.nan, 0.0, 0.0]))], FRAME)


def test_stations_stay_inside_the_range_and_the_band() -> None:
    base = np.array([0.0, 0.0, 100.0])
    nodes = [np.array([300.0, 0.0, 100.0]), np.array([600.0, 0.0, 200.0]),
             np.array([700.0, 0.0, 150.0])]  # fmt: skip
    out = stations(base, nodes, [1, None, 3], comm_range_m=300.0, agl_band_m=(50.0, 200.0),
                   ground_m=lambda x, y: 0.0)  # fmt: skip
    assert set(out) == {1, 3}
    s1 = out[1]
    assert np.linalg.norm(s1 - base) <= 300.0 - STATION_MARGIN_M + 1e-9
    assert np.linalg.norm(out[3] - nodes[2]) < 0.3  # short link, only the band's margin
    # the lost node's place is still the link the next one is kept within
    for s in out.values():
        assert 50.0 + STATION_MARGIN_M - 1e-9 <= s[2] <= 200.0 - STATION_MARGIN_M + 1e-9


def test_stations_walk_the_chain_from_the_base() -> None:
    base = np.array([0.0, 0.0, 100.0])
    nodes = [base + np.array([300.0 * (k + 1), 0, 0]) for k in range(4)]
    out = stations(base, nodes, [1, 2, 3, 4], comm_range_m=300.0, agl_band_m=(0.0, 500.0),
                   ground_m=lambda x, y: 0.0)  # fmt: skip
    prev = base
    for k in range(1, 5):
        assert np.linalg.norm(out[k] - prev) <= 300.0 - STATION_MARGIN_M + 1e-9
        prev = out[k]


# --- fleet ----------------------------------------------------------------------------------
def test_uav_numbers_follow_the_direction_of_the_destination() -> None:
    base, target = np.array([0.0, 0.0, 0.0]), np.array([100.0, 100.0, 0.0])
    homes = {1: (-10, -10), 2: (0, -10), 3: (10, -10), 4: (-10, 0), 5: (0, 0), 6: (10, 0)}
    fleet = [FleetVehicle(s, None, "x", home_m=np.array([*xy, 0.0])) for s, xy in homes.items()]
    fleet.append(FleetVehicle(7, None, "x"))  # no home: last
    ordered = assign_uav_ids(fleet, base, target)
    assert [v.sysid for v in ordered] == [6, 3, 5, 2, 4, 1, 7]
    assert [v.uav_id for v in ordered] == list(range(1, 8))


# --- observations and losses ----------------------------------------------------------------
class _Snap:
    def __init__(self) -> None:
        self.snap = telemetry()

    def latest(self) -> Telemetry:
        return self.snap


def telemetry(**changes: object) -> Telemetry:
    base = Telemetry(
        sysid=1, flavour=Flavour.PX4, vehicle_type=2, armed=True, mode="OFFBOARD",
        custom_mode=0, base_mode=0, system_status=4,
        position=GlobalPosition(ORIGIN.lat_deg, ORIGIN.lon_deg, 500.0, 100.0),
        velocity_ned_mps=(1.0, 2.0, -0.5), heading_deg=0.0, landed_state=LandedState.IN_AIR,
        battery=None, gps=None, health=None, home=None, heartbeat_age_s=0.1,
        link=LinkStats(), status_text=None, time_boot_ms=1000,
    )  # fmt: skip
    return dataclasses.replace(base, **changes)


def vehicle(**changes: object) -> tuple[FleetVehicle, _Snap]:
    """A vehicle seen at mission time 10 s; silent (no HEARTBEAT for ``heartbeat_age_s``)
    means its last position is that old too."""
    link = _Snap()
    link.snap = telemetry(**changes)
    v = FleetVehicle(1, link, "x", uav_id=1, airborne=True)
    v.mode_watch.control_mode = "OFFBOARD"
    age = link.snap.heartbeat_age_s
    if age is not None and age > 1.0:
        v.last_boot_ms = link.snap.time_boot_ms
        v.last_fix_s = 10.0 - age
    return v, link


def test_an_observation_is_the_telemetry_in_the_mission_frame() -> None:
    v, _ = vehicle()
    obs, losses, _ = observe([v], FRAME, 10.0, ObserveParams())
    assert not losses
    assert obs[0].available
    assert obs[0].position_m == pytest.approx([0.0, 0.0, 500.0 - ORIGIN.alt_m], abs=1e-6)
    assert obs[0].velocity_mps == pytest.approx([2.0, 1.0, 0.5])  # ENU from NED


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"heartbeat_age_s": 6.0}, "no HEARTBEAT for 6.0 s"),
        ({"armed": False}, "disarmed in flight"),
        ({"mode": "AUTO.RTL"}, "switched from OFFBOARD to AUTO.RTL"),
        ({"mode": "AUTO.LAND"}, "switched from OFFBOARD to AUTO.LAND"),
    ],
)
def test_losses_say_why(changes: dict[str, object], reason: str) -> None:
    v, _ = vehicle(**changes)
    obs, losses, _ = observe([v], FRAME, 10.0, ObserveParams())
    assert [loss.reason[: len(reason)] for loss in losses] == [reason]
    if reason.startswith("no "):
        # a silence: lost or only cut off beyond a broken chain, the executor decides
        assert losses[0].silent
        assert not v.lost
        assert obs == []
        v.lost = True  # what the executor does when nothing explains the silence
        obs, _, _ = observe([v], FRAME, 10.0, ObserveParams())
    else:
        assert not losses[0].silent
        assert v.lost
    assert obs[0].available is False
    assert obs[0].flying is (reason != "disarmed in flight")
    # once lost, always unavailable, and the loss is reported once
    obs, losses, _ = observe([v], FRAME, 11.0, ObserveParams())
    assert not losses
    assert [o.available for o in obs] == [False]


def test_lost_heartbeats_among_fresh_positions_are_no_silence() -> None:
    v, link = vehicle()
    observe([v], FRAME, 10.0, ObserveParams())
    link.snap = dataclasses.replace(link.snap, heartbeat_age_s=7.0, time_boot_ms=8000)
    _, losses, _ = observe([v], FRAME, 17.0, ObserveParams())
    assert not losses


def test_a_silence_must_also_last_in_wall_time_at_a_high_speedup() -> None:
    v, _ = vehicle(heartbeat_age_s=6.0)  # 6 s of mission time = 60 ms at 100x
    _, losses, _ = observe([v], FRAME, 10.0, ObserveParams(speedup=100.0))
    assert not losses
    v, _ = vehicle(heartbeat_age_s=26.0)  # 0.26 s of wall time
    _, losses, _ = observe([v], FRAME, 10.0, ObserveParams(speedup=100.0))
    assert len(losses) == 1


def test_a_hold_mode_is_a_slip_until_the_grace_runs_out() -> None:
    v, link = vehicle(mode="AUTO.LOITER")
    params = ObserveParams(mode_grace_s=5.0)
    _, losses, _ = observe([v], FRAME, 10.0, params)
    assert not losses
    assert v.mode_watch.slipped
    link.snap = dataclasses.replace(link.snap, time_boot_ms=4000)
    _, losses, _ = observe([v], FRAME, 14.0, params)
    assert not losses
    link.snap = dataclasses.replace(link.snap, time_boot_ms=6000)
    _, losses, _ = observe([v], FRAME, 15.5, params)
    assert [loss.reason for loss in losses] == [
        "left OFFBOARD for AUTO.LOITER and did not come back"
    ]


def test_every_vehicle_silent_at_once_is_an_outage_not_a_loss() -> None:
    fleet = [vehicle(heartbeat_age_s=8.0) for _ in range(3)]
    vehicles = [v for v, _ in fleet]
    for k, v in enumerate(vehicles):
        v.sysid = v.uav_id = k + 1
    obs, losses, outage = observe(vehicles, FRAME, 10.0, ObserveParams(outage_timeout_s=30.0))
    assert outage == 8.0
    assert not losses
    assert obs == []  # nothing new is known of anyone
    # one of them heard again: the others are lost, each on its own
    fleet[0][1].snap = dataclasses.replace(fleet[0][1].snap, heartbeat_age_s=0.1,
                                           time_boot_ms=9000)  # fmt: skip
    _, losses, outage = observe(vehicles, FRAME, 10.1, ObserveParams(outage_timeout_s=30.0))
    assert outage is None
    assert sorted(loss.vehicle.sysid for loss in losses) == [2, 3]


def test_an_outage_longer_than_its_timeout_loses_everyone() -> None:
    vehicles = []
    for k in range(2):
        v, _ = vehicle(heartbeat_age_s=31.0)
        v.sysid = v.uav_id = k + 1
        vehicles.append(v)
    _, losses, outage = observe(vehicles, FRAME, 10.0, ObserveParams(outage_timeout_s=30.0))
    assert outage is None
    assert len(losses) == 2


def test_a_late_step_judges_nobody() -> None:
    v, _ = vehicle(heartbeat_age_s=6.0)
    _, losses, _ = observe([v], FRAME, 10.0, ObserveParams(), judge=False)
    assert not losses
    assert not v.lost


def test_a_position_that_stops_changing_is_a_loss() -> None:
    v, _ = vehicle()
    observe([v], FRAME, 10.0, ObserveParams())  # the first fix
    _, losses, _ = observe([v], FRAME, 16.0, ObserveParams())  # same time_boot_ms for 6 s
    assert [loss.reason[:11] for loss in losses] == ["no position"]


# --- recorder -------------------------------------------------------------------------------
def test_the_recorder_samples_paths_and_measures_clearance(demo: Mission) -> None:
    cfg = config_from_mission(demo)
    state = initial_state(cfg)
    flying = dataclasses.replace(state.uavs[0], phase=state.uavs[0].phase.__class__("explore"))
    state = dataclasses.replace(state, uavs=(flying, *state.uavs[1:]))
    rec = LiveRecorder(demo)
    centre = demo.obstacles.centers_m[0]
    radius = demo.obstacles.radii_m[0] + demo.uav.size
    for k in range(21):  # 2 s at 10 Hz, passing 5 m from the first obstacle's wall
        t = 0.1 * k
        p = np.array([centre[0] - 50 + 50 * t, centre[1] + radius + 5.0, 1000.0])
        rec.record(dataclasses.replace(state, time_s=t), {1: p})
    result = rec.result(state)
    assert len(result.paths_m[1]) == 5  # t = 0, 0.5, 1.0, 1.5, 2.0
    assert result.min_clearance_m[1] == pytest.approx(5.0, abs=1e-6)


# --- events ---------------------------------------------------------------------------------
def test_planner_events_become_payloads_with_both_numbers() -> None:
    phase = Event.make(12.3456, EventKind.PHASE, 2, **{"from": "assigned", "to": "explore"})
    p = planner_event(phase, {2: 5})
    assert p == {"kind": "state", "time_s": 12.346, "sysid": 5, "uav_id": 2,
                 "from": "assigned", "to": "explore"}  # fmt: skip
    search = Event.make(1.0, EventKind.SEARCH, 2, best_m=(np.float64(1.5), 2.0, 3.0),
                        convergence=(1.0, 0.5), best_cost=np.float64(math.inf))  # fmt: skip
    q = planner_event(search, {2: 5})
    assert q["best_m"] == [1.5, 2.0, 3.0]
    assert q["best_cost"] is None
    assert "convergence" not in q
    assert live_event("paused", 3.0) == {"kind": "paused", "time_s": 3.0, "sysid": None}
    # degrees keep every digit (0.0001 deg is 11 m), metres are rounded to 0.1 mm
    fleet = live_event("fleet", 0.0, origin={"lat_deg": 36.446251234, "alt_m": 1.234567})
    assert fleet["origin"] == {"lat_deg": 36.446251234, "alt_m": 1.2346}


# --- the tlog's setpoint check --------------------------------------------------------------
def test_the_tlog_check_measures_rates_in_vehicle_time(tmp_path: Path) -> None:
    path = tmp_path / "mission.tlog"
    speedup = 20.0
    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    offboard = 6 << 16
    with TlogWriter(path) as w:
        for k in range(2000):  # 100 s of vehicle time, 5 s of wall time
            sim = 0.05 * k
            wall_us = 1_700_000_000_000_000 + round(sim / speedup * 1e6)
            airborne = 10.0 <= sim < 90.0
            if k % 20 == 0:
                hb = mav.heartbeat_encode(2, 12, 129, offboard if airborne else 0, 4)
                w.write(hb.pack(mav), wall_us)
                mav.seq = (mav.seq + 1) % 256
            if k % 2 == 0:
                rel = 50_000 if airborne else 0
                gp = mav.global_position_int_encode(round(sim * 1000), 0, 0, 0, rel, 0, 0, 0, 0)
                w.write(gp.pack(mav), wall_us)
                mav.seq = (mav.seq + 1) % 256
            gap = 30.0 <= sim < 31.0  # a 1 s hole in the stream
            if k % 1 == 0 and not gap:  # 20 Hz of setpoints
                sp = gcs.set_position_target_global_int_encode(0, 3, 1, 5, 0, 0, 0, 0.0, 0, 0,
                                                               0, 0, 0, 0, 0.0, 0.0)  # fmt: skip
                w.write(sp.pack(gcs), wall_us + 1)
    check = check_tlog(path)
    s = check.streams[3]
    assert s.time_ratio == pytest.approx(speedup, rel=1e-3)
    assert s.controlled_s == pytest.approx(80.0, abs=1.5)
    assert s.rate_hz == pytest.approx((20 * 80 - 20) / 80, abs=0.1)  # the hole: 20 fewer
    assert s.max_gap_s == pytest.approx(1.05, abs=0.06)
    assert check.seq_gaps[3] == 0
    assert not check.stats.damaged


# --- steering -------------------------------------------------------------------------------
def test_link_timings_follow_the_speedup_down_to_a_floor() -> None:
    from ground_station.executor.app import link_config_for  # noqa: PLC0415

    real = link_config_for(1.0, 0.1)
    assert (real.setpoint_period_s, real.heartbeat_period_s) == (0.1, 1.0)
    assert (real.command_timeout_s, real.confirm_timeout_s) == (1.0, 3.0)
    fast = link_config_for(20.0, 0.1)
    assert fast.setpoint_period_s == pytest.approx(0.005)  # 0.1 s of mission time
    assert fast.heartbeat_period_s == pytest.approx(0.05)
    assert fast.command_timeout_s == pytest.approx(0.1)  # the floor, not 0.05
    assert fast.confirm_timeout_s == pytest.approx(0.25)


def test_the_feed_forward_stays_within_the_vehicles_own_limits() -> None:
    limits = SpeedLimits(horizontal_mps=10.0, up_mps=2.5, down_mps=1.5)
    p = np.array([1.0, 2.0, 3.0])
    fast = within_limits(Target(3, p, np.array([12.0, -16.0, -12.0])), limits)  # ENU
    assert fast.velocity_mps is not None
    assert fast.velocity_mps == pytest.approx([6.0, -8.0, -1.5])  # the direction kept
    assert fast.position_m == pytest.approx(p)  # no lead: the position as it was
    assert fast.sysid == 3
    # a carrot 0.5 s ahead of where the vehicle is moves back along the limited velocity
    here = np.array([100.0, 200.0, 300.0])
    lead = within_limits(carrot(here, np.array([12.0, -16.0, -12.0]), 0.5), limits, 0.5)
    assert lead.position_m == pytest.approx(here + np.array([6.0, -8.0, -1.5]) * 0.5)
    up = within_limits(Target(3, p, np.array([0.0, 0.0, 15.0])), limits)
    assert up.velocity_mps == pytest.approx([0.0, 0.0, 2.5])
    slow = Target(3, p, np.array([3.0, 4.0, -1.0]))
    assert within_limits(slow, limits) is slow
    assert within_limits(Target(3, p), limits).velocity_mps is None  # a hold stays a hold
    assert within_limits(slow, None) is slow  # limits unknown: as the planner asks
    ned = to_global([fast], FRAME)[0].velocity_ned_mps
    assert ned == pytest.approx((-8.0, 6.0, 1.5))  # NED: down is positive
