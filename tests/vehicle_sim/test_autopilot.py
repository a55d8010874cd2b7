"""Autopilot logic of both flavours, without sockets, on a virtual clock."""

from __future__ import annotations

import math

import pytest
from support.simkit import GROUND_M, Sim, make_sim

from vehicle_sim.flavours import ARDUPILOT, PX4, Mode
from vehicle_sim.intents import (
    ACCEPTED,
    DENIED,
    FAILED,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    Command,
    Faults,
    MissionItem,
    Setpoint,
)

ARM = Command(400, 1.0)
DISARM = Command(400, 0.0)


def guided_takeoff(sim: Sim, alt_m: float = 20.0) -> None:
    ap = sim.ap
    assert ap.set_mode(Mode.GUIDED, sim.t_s) == ACCEPTED
    assert ap.command(ARM, sim.t_s) == ACCEPTED
    assert ap.command(Command(22, p7=alt_m), sim.t_s) == ACCEPTED
    sim.run_until(lambda: ap.state.z_m >= GROUND_M + alt_m - 0.3, 30.0)


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_mode_encodings_round_trip(flavour) -> None:
    for mode, custom in flavour.modes.items():
        assert flavour.mode_from_custom(custom) is mode
        base = flavour.base_mode(mode, armed=True)
        assert base & 1
        assert base & 128
    assert flavour.mode_from_custom(0x7F7F7F7F) is None


def test_px4_encodings_match_px4_custom_mode_h() -> None:
    assert PX4.custom_mode(Mode.OFFBOARD) == 6 << 16
    assert PX4.custom_mode(Mode.HOLD) == (4 << 16) | (3 << 24)
    assert PX4.custom_mode(Mode.LAND) == (4 << 16) | (6 << 24)
    assert PX4.mode_from_command(4, 2) is Mode.TAKEOFF
    assert ARDUPILOT.custom_mode(Mode.GUIDED) == 4
    assert ARDUPILOT.custom_mode(Mode.BRAKE) == 17


@pytest.mark.parametrize(("flavour", "refusal"), [(PX4, TEMPORARILY_REJECTED), (ARDUPILOT, FAILED)])
@pytest.mark.parametrize(("fault", "text"), [
    (Faults(no_gps=True), "GPS"), (Faults(low_battery=True), "attery"),
])  # fmt: skip
def test_preflight_faults_refuse_to_arm_with_a_reason(flavour, refusal, fault, text) -> None:
    sim = make_sim(flavour, fault)
    assert sim.ap.command(ARM, 0.0) == refusal
    assert not sim.ap.armed
    assert any(text in t for t in sim.texts())
    assert sim.ap.command(Command(400, 1.0, 21196.0), 0.0) == ACCEPTED  # forced arm skips checks


def test_no_fence_fault_removes_the_fence_parameters() -> None:
    assert "FENCE_ENABLE" not in make_sim(ARDUPILOT, Faults(no_fence=True)).ap.params
    assert "GF_ACTION" not in make_sim(PX4, Faults(no_fence=True)).ap.params
    assert "GF_ACTION" in make_sim(PX4).ap.params


def test_px4_takeoff_altitude_is_amsl_and_nan_means_mis_takeoff_alt(px4: Sim) -> None:
    ap = px4.ap
    assert ap.command(ARM, 0.0) == ACCEPTED
    assert ap.command(Command(22, p7=GROUND_M + 20.0), 0.0) == ACCEPTED
    assert ap.mode is Mode.TAKEOFF
    px4.run_until(lambda: ap.mode is Mode.HOLD, 40.0)
    assert ap.state.z_m == pytest.approx(GROUND_M + 20.0, abs=0.6)
    px4.run(5.0)
    assert ap.state.z_m == pytest.approx(GROUND_M + 20.0, abs=0.05)
    other = make_sim(PX4)
    other.ap.command(ARM, 0.0)
    other.ap.command(Command(22, *([math.nan] * 7)), 0.0)
    other.run_until(lambda: other.ap.mode is Mode.HOLD, 20.0)
    other.run(3.0)
    assert other.ap.state.z_m == pytest.approx(GROUND_M + 2.5, abs=0.05)  # MIS_TAKEOFF_ALT


def test_ardupilot_takeoff_only_in_guided_armed_on_the_ground(ardu: Sim) -> None:
    ap = ardu.ap
    assert ap.command(Command(22, p7=20.0), 0.0) == FAILED  # STABILIZE
    assert ap.set_mode(Mode.GUIDED, 0.0) == ACCEPTED
    assert ap.command(Command(22, p7=20.0), 0.0) == FAILED  # not armed
    assert ap.command(ARM, 0.0) == ACCEPTED
    assert ap.command(Command(22, p7=20.0), 0.0) == ACCEPTED  # above home
    ardu.run(15.0)
    assert ap.state.z_m == pytest.approx(GROUND_M + 20.0, abs=0.3)
    assert ap.command(Command(22, p7=30.0), ardu.t_s) == FAILED  # already flying
    assert len(ardu.texts()) >= 3


def test_ardupilot_position_targets_need_guided_and_armed(ardu: Sim) -> None:
    ap = ardu.ap
    assert not ap.position_target(Setpoint(10.0, 0.0, GROUND_M + 10.0), 0.0)
    guided_takeoff(ardu)
    assert ap.position_target(Setpoint(30.0, -20.0, GROUND_M + 25.0), ardu.t_s)
    ardu.run(20.0)
    st = ap.state
    assert math.dist((st.x_m, st.y_m, st.z_m), (30.0, -20.0, GROUND_M + 25.0)) < 0.1


def test_ardupilot_velocity_targets_expire_after_guid_timeout(ardu: Sim) -> None:
    ap = ardu.ap
    guided_takeoff(ardu)
    ap.position_target(Setpoint(vx_mps=4.0, vy_mps=0.0, vz_mps=0.0), ardu.t_s)
    ardu.run(2.0)
    assert ap.state.vx_mps > 3.0
    ardu.run(1.2)  # GUID_TIMEOUT = 3 s since the target
    assert ap.state.vx_mps < 3.0  # braking
    stopped_x = ap.state.x_m
    ardu.run(6.0)
    assert abs(ap.state.vx_mps) < 0.05
    assert abs(ap.state.x_m - stopped_x) < 4.0


def test_px4_offboard_needs_setpoints_first_and_follows_them(px4: Sim) -> None:
    ap = px4.ap
    assert ap.command(Command(176, 129.0, 6.0, 0.0), 0.0) == TEMPORARILY_REJECTED
    target = Setpoint(15.0, 25.0, GROUND_M + 12.0, yaw_rad=math.pi / 2)
    ap.position_target(target, 0.0)
    assert ap.command(Command(176, 129.0, 6.0, 0.0), 0.0) == ACCEPTED
    assert ap.command(ARM, 0.0) == ACCEPTED
    px4.run(25.0, every=lambda t: ap.position_target(target, t))
    st = ap.state
    assert math.dist((st.x_m, st.y_m, st.z_m), (15.0, 25.0, GROUND_M + 12.0)) < 0.05
    assert st.yaw_rad == pytest.approx(math.pi / 2, abs=1e-3)


def test_land_touches_down_and_disarms(px4: Sim, ardu: Sim) -> None:
    for sim in (px4, ardu):
        ap = sim.ap
        if ap.flavour is PX4:
            ap.command(ARM, 0.0)
            ap.command(Command(22), 0.0)
            sim.run_until(lambda ap=ap: ap.mode is Mode.HOLD, 20.0)
        else:
            guided_takeoff(sim, 8.0)
        assert ap.command(Command(21), sim.t_s) == ACCEPTED
        sim.run_until(lambda ap=ap: not ap.armed, 60.0)
        assert ap.state.on_ground
        assert not ap.state.crashed


def test_px4_preflight_auto_disarm(px4: Sim) -> None:
    px4.ap.command(ARM, 0.0)
    took = px4.run_until(lambda: not px4.ap.armed, 15.0)
    assert took == pytest.approx(10.0, abs=0.1)  # COM_DISARM_PRFLT
    assert "Disarmed by auto preflight disarming" in px4.texts()


def test_rtl_returns_home_and_lands(ardu: Sim) -> None:
    ap = ardu.ap
    guided_takeoff(ardu, 10.0)
    ap.position_target(Setpoint(60.0, 40.0, GROUND_M + 10.0), ardu.t_s)
    ardu.run(20.0)
    assert ap.command(Command(20), ardu.t_s) == ACCEPTED
    top = 0.0
    while ap.armed:
        ardu.run(0.5)
        top = max(top, ap.state.z_m)
        assert ardu.t_s < 200
    assert top == pytest.approx(GROUND_M + 15.0, abs=0.6)  # RTL_ALT 1500 cm
    assert math.hypot(ap.state.x_m, ap.state.y_m) < 0.5


def test_disarm_in_the_air_is_refused_unless_forced(px4: Sim) -> None:
    ap = px4.ap
    ap.command(ARM, 0.0)
    ap.command(Command(22), 0.0)
    px4.run(5.0)
    assert ap.command(DISARM, px4.t_s) == TEMPORARILY_REJECTED
    assert ap.command(Command(400, 0.0, 21196.0), px4.t_s) == ACCEPTED
    px4.run(5.0)
    assert ap.state.crashed


def test_unknown_and_malformed_commands_are_answered_not_raised(px4: Sim, ardu: Sim) -> None:
    for sim in (px4, ardu):
        assert sim.ap.command(Command(31337), 0.0) == UNSUPPORTED
        assert sim.ap.command(Command(400, math.nan), 0.0) == DENIED
        assert sim.ap.command(Command(176, math.nan, math.nan), 0.0) == DENIED
        nan_cmd = Command(192, *([math.nan] * 7))
        assert sim.ap.command(nan_cmd, 0.0) in (TEMPORARILY_REJECTED, FAILED)
    assert px4.ap.set_custom_mode(1, 0x12345678, 0.0) == TEMPORARILY_REJECTED
    assert ardu.ap.set_custom_mode(1, 99, 0.0) == FAILED


def test_collisions_are_fatal_by_default_and_can_be_reported_only() -> None:
    for fatal in (True, False):
        sim = make_sim(ARDUPILOT, collisions_fatal=fatal)
        guided_takeoff(sim, 15.0)
        sim.ap.collide("obstacle 2")
        sim.run(5.0)
        assert sim.ap.state.crashed is fatal
        assert "Collision with obstacle 2" in sim.texts()


def test_px4_mission_runs_and_reports_each_item(px4: Sim) -> None:
    ap = px4.ap
    lat, lon, _ = ap.frame.to_geodetic(40.0, 0.0, 0.0)
    items = (
        MissionItem(0, 3, 22, z=10.0),
        MissionItem(1, 3, 16, x=round(lat * 1e7), y=round(lon * 1e7), z=10.0, param2=1.0),
        MissionItem(2, 3, 21, x=round(lat * 1e7), y=round(lon * 1e7)),
    )
    ap.set_mission(items)
    assert ap.set_mode(Mode.MISSION, 0.0) == ACCEPTED
    assert ap.command(ARM, 0.0) == ACCEPTED
    px4.run_until(lambda: not ap.armed, 120.0)
    reached = [seq for kind, seq in ap.events if kind == "reached"]
    assert reached == [0, 1, 2]
    assert ap.state.x_m == pytest.approx(40.0, abs=1.0)
    assert ap.state.on_ground
