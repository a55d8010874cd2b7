"""Failsafe decisions on a virtual clock: pure function tests, then whole-vehicle ones."""

from __future__ import annotations

import math

import pytest
from support.simkit import Sim, make_sim

from vehicle_sim.failsafe import Action, FailsafeInputs, FailsafeMemory, evaluate
from vehicle_sim.flavours import ARDUPILOT, PX4, Mode
from vehicle_sim.intents import Command, Faults, Setpoint
from vehicle_sim.params import ARDUPILOT_PARAMS, PX4_PARAMS, ParamStore


def timeline(inputs_at, params: ParamStore, *, px4: bool, until_s: float, dt_s: float = 0.1):
    """Evaluate every dt on a virtual clock; -> [(t, action)] for actions other than NONE."""
    memory = FailsafeMemory()
    out = []
    for k in range(round(until_s / dt_s) + 1):
        t = k * dt_s
        decision = evaluate(inputs_at(t), params, memory, flavour=PX4 if px4 else ARDUPILOT)
        memory = decision.memory
        if decision.action is not Action.NONE:
            out.append((round(t, 3), decision.action))
    return out


def test_px4_offboard_loss_holds_at_once_then_takes_com_obl_rc_act_after_the_delay() -> None:
    params = ParamStore(PX4_PARAMS, {"COM_OBL_RC_ACT": 4})  # 4 = Land

    def at(t: float) -> FailsafeInputs:  # setpoints stop at t = 2 s
        return FailsafeInputs(t, armed=True, landed=False, mode=Mode.OFFBOARD,
                              last_setpoint_s=min(t, 2.0))  # fmt: skip

    events = timeline(at, params, px4=True, until_s=12.0)
    # COM_OF_LOSS_T = 1 s: Hold just after 3 s; COM_FAIL_ACT_T = 5 s later: Land
    assert events[0][1] is Action.HOLD
    assert 3.0 <= events[0][0] <= 3.2
    assert events[1][1] is Action.LAND
    assert events[1][0] == pytest.approx(events[0][0] + 5.0)
    assert len(events) == 2


def test_px4_datalink_loss_needs_a_gcs_seen_and_waits_com_dl_loss_t() -> None:
    params = ParamStore(PX4_PARAMS, {"COM_FAIL_ACT_T": 0.0})
    never = timeline(lambda t: FailsafeInputs(t, True, False, Mode.HOLD), params, px4=True,
                     until_s=30.0)  # fmt: skip
    assert never == []
    events = timeline(
        lambda t: FailsafeInputs(t, True, False, Mode.HOLD, last_gcs_s=min(t, 1.0)),
        params, px4=True, until_s=30.0,
    )  # fmt: skip
    assert events[0][1] is Action.RTL  # NAV_DLL_ACT = 2
    assert 11.0 <= events[0][0] <= 11.2  # COM_DL_LOSS_T = 10 s after the last heartbeat


def test_ardupilot_gcs_failsafe_rtl_in_air_and_disarm_on_the_ground() -> None:
    params = ParamStore(ARDUPILOT_PARAMS)
    air = timeline(lambda t: FailsafeInputs(t, True, False, Mode.GUIDED, last_gcs_s=min(t, 3.0)),
                   params, px4=False, until_s=20.0)  # fmt: skip
    assert air[0][1] is Action.RTL
    assert 8.0 <= air[0][0] <= 8.2
    ground = timeline(lambda t: FailsafeInputs(t, True, True, Mode.GUIDED, last_gcs_s=0.0),
                      params, px4=False, until_s=10.0)  # fmt: skip
    assert ground[0][1] is Action.DISARM


def test_ardupilot_gcs_failsafe_off_when_fs_gcs_enable_is_0() -> None:
    params = ParamStore(ARDUPILOT_PARAMS, {"FS_GCS_ENABLE": 0})
    events = timeline(lambda t: FailsafeInputs(t, True, False, Mode.GUIDED, last_gcs_s=0.0),
                      params, px4=False, until_s=30.0)  # fmt: skip
    assert events == []


@pytest.mark.parametrize(("flavour_params", "px4", "overrides", "expected"), [
    (PX4_PARAMS, True, {"GF_MAX_HOR_DIST": 100.0, "GF_ACTION": 3}, Action.HOLD),  # RTL after delay
    (PX4_PARAMS, True, {"GF_MAX_HOR_DIST": 100.0, "GF_ACTION": 4}, Action.TERMINATE),
    (ARDUPILOT_PARAMS, False, {"FENCE_ENABLE": 1, "FENCE_RADIUS": 100.0}, Action.RTL),
    (ARDUPILOT_PARAMS, False, {"FENCE_ENABLE": 1, "FENCE_RADIUS": 100.0, "FENCE_ACTION": 2},
     Action.LAND),
])  # fmt: skip
def test_geofence_breach_takes_the_configured_action(flavour_params, px4, overrides,
                                                     expected) -> None:  # fmt: skip
    params = ParamStore(flavour_params, overrides)

    def at(t: float) -> FailsafeInputs:  # flying outwards at 10 m/s
        return FailsafeInputs(t, True, False, Mode.HOLD, distance_from_home_m=10.0 * t)

    events = timeline(at, params, px4=px4, until_s=20.0)
    assert events[0][1] is expected
    assert 10.0 <= events[0][0] <= 10.2


def test_battery_levels_escalate() -> None:
    params = ParamStore(PX4_PARAMS, {"COM_FAIL_ACT_T": 0.0})

    def at(t: float) -> FailsafeInputs:  # 1 % per second from 20 %
        return FailsafeInputs(t, True, False, Mode.HOLD, battery_fraction=0.2 - 0.01 * t)

    events = timeline(at, params, px4=True, until_s=19.0, dt_s=0.5)
    assert [a for _, a in events] == [Action.WARN, Action.RTL, Action.LAND]


def run_offboard(sim: Sim) -> None:
    ap = sim.ap
    assert ap.command(Command(400, 1.0), sim.t_s) == 0
    assert ap.command(Command(22), sim.t_s) == 0  # NaN altitude: MIS_TAKEOFF_ALT
    sim.run_until(lambda: ap.mode is Mode.HOLD, 30.0)
    here = ap.state
    ap.position_target(Setpoint(here.x_m, here.y_m, here.z_m + 5.0), sim.t_s)
    assert ap.command(Command(176, 129.0, 6.0, 0.0), sim.t_s) == 0
    assert ap.mode is Mode.OFFBOARD


def test_px4_vehicle_leaves_offboard_within_com_of_loss_t(px4: Sim) -> None:
    run_offboard(px4)
    ap = px4.ap
    target = Setpoint(20.0, 10.0, ap.state.z_m + 5.0)
    px4.run(5.0, every=lambda t: ap.position_target(target, t))
    last_sp = px4.t_s
    took = px4.run_until(lambda: ap.mode is not Mode.OFFBOARD, 5.0)
    assert ap.mode is Mode.HOLD
    assert took <= ap.params["COM_OF_LOSS_T"] + 0.15
    assert px4.t_s - last_sp > ap.params["COM_OF_LOSS_T"]
    assert "Failsafe activated: no offboard signal" in px4.texts()


def test_ardupilot_vehicle_rtls_when_its_gcs_goes_quiet(ardu: Sim) -> None:
    ap = ardu.ap
    ap.gcs_heartbeat(245, 6, ardu.t_s)  # MAVSDK's default id: not SYSID_MYGCS, ignored
    assert math.isnan(ap.last_gcs_s)
    ap.gcs_heartbeat(255, 6, ardu.t_s)
    assert ap.set_mode(Mode.GUIDED, ardu.t_s) == 0
    assert ap.command(Command(400, 1.0), ardu.t_s) == 0
    assert ap.command(Command(22, p7=20.0), ardu.t_s) == 0
    ardu.run(3.0, every=lambda t: ap.gcs_heartbeat(255, 6, t))
    quiet_since = ardu.t_s
    took = ardu.run_until(lambda: ap.mode is Mode.RTL, 10.0)
    assert 5.0 <= took <= 5.0 + 0.2  # FS_GCS_TIMEOUT
    assert ardu.t_s - quiet_since >= ap.params["FS_GCS_TIMEOUT"]
    assert "GCS Failsafe" in ardu.texts()


def test_fs_gcs_off_fault_sets_the_factory_value() -> None:
    assert make_sim(ARDUPILOT, Faults(fs_gcs_off=True)).ap.params["FS_GCS_ENABLE"] == 0
    assert make_sim(PX4, Faults(fs_gcs_off=True)).ap.params["NAV_DLL_ACT"] == 0


def test_battery_failsafe_on_a_flying_vehicle_returns_home(ardu: Sim) -> None:
    ap = ardu.ap
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.command(Command(400, 1.0), 0.0)
    ap.command(Command(22, p7=10.0), 0.0)
    ardu.run(10.0)
    ap.force_battery(0.15)  # 750 mAh left < BATT_LOW_MAH 1000
    ardu.run(0.5)
    assert ap.mode is Mode.RTL
    assert "Battery 1 is low" in ardu.texts()


@pytest.mark.parametrize(("mode", "options", "action", "text"), [
    (Mode.GUIDED, 16, Action.RTL, "GCS Failsafe"),  # GUIDED is_autopilot(): bit 4 spares it not
    (Mode.GUIDED, 4, Action.RTL, "GCS Failsafe"),  # bit 2 is RC_CONTINUE_IF_GUIDED: RC only
    (Mode.HOLD, 16, Action.WARN, "GCS Failsafe - Continuing Pilot Control"),  # LOITER
    (Mode.ALTCTL, 16, Action.WARN, "GCS Failsafe - Continuing Pilot Control"),
    (Mode.HOLD, 0, Action.RTL, "GCS Failsafe"),
    (Mode.MISSION, 2, Action.WARN, "GCS Failsafe - Continuing Auto Mode"),
    (Mode.MISSION, 16, Action.RTL, "GCS Failsafe"),
    (Mode.LAND, 8, Action.WARN, "GCS Failsafe - Continuing Landing"),
])  # fmt: skip
def test_ardupilot_fs_options_decide_what_the_gcs_failsafe_does_in_each_mode(
    mode: Mode, options: int, action: Action, text: str
) -> None:
    # ArduCopter/events.cpp failsafe_gcs_on_event, FS_OPTIONS bits of ArduCopter/Copter.h
    params = ParamStore(ARDUPILOT_PARAMS, {"FS_OPTIONS": options})
    memory, seen = FailsafeMemory(), []
    for k in range(100):
        d = evaluate(FailsafeInputs(k * 0.1, True, False, mode, last_gcs_s=0.0), params, memory,
                     flavour=ARDUPILOT)  # fmt: skip
        memory = d.memory
        seen += [(d.action, m) for _, m in d.messages]
    assert seen == [(action, text)]


def test_ardupilot_factory_fs_options_is_16() -> None:
    assert ParamStore(ARDUPILOT_PARAMS)["FS_OPTIONS"] == 16  # ArduCopter 4.1 and later


def _airborne_ardupilot(ardu: Sim, alt_m: float = 30.0) -> None:
    ap = ardu.ap
    assert ap.set_mode(Mode.GUIDED, ardu.t_s) == 0
    assert ap.command(Command(400, 1.0), ardu.t_s) == 0
    assert ap.command(Command(22, p7=alt_m), ardu.t_s) == 0
    ardu.run_until(lambda: ap.state.z_m - ap.home_z() >= alt_m - 0.3, 60.0)
    ardu.run(3.0)


def test_ardupilot_loiter_without_rc_sinks_at_pilot_speed_and_lands(ardu: Sim) -> None:
    """ArduCopter LOITER follows the throttle stick, at its bottom without RC: it sinks at
    PILOT_SPEED_DN (0: PILOT_SPEED_UP, 2.5 m/s), lands and disarms after DISARM_DELAY, as
    real ArduCopter 4.6 SITL did with the relays left in LOITER."""
    _airborne_ardupilot(ardu)
    ap = ardu.ap
    x0, y0 = ap.state.x_m, ap.state.y_m
    assert ap.set_mode(Mode.HOLD, ardu.t_s) == 0
    ardu.run(4.0)
    assert ap.state.vz_mps == pytest.approx(-2.5, abs=0.1)
    ardu.run_until(lambda: ap.state.on_ground, 30.0)
    assert math.hypot(ap.state.x_m - x0, ap.state.y_m - y0) < 1.0  # the sticks centred
    took = ardu.run_until(lambda: not ap.armed, 15.0)
    assert took == pytest.approx(ap.params["DISARM_DELAY"], abs=0.2)


def test_ardupilot_loiter_holds_its_altitude_with_the_throttle_centred(ardu: Sim) -> None:
    _airborne_ardupilot(ardu)
    ap = ardu.ap
    z0 = ap.state.z_m
    assert ap.set_mode(Mode.HOLD, ardu.t_s) == 0
    # MANUAL_CONTROL z 500 from SYSID_MYGCS, the stick centred, renewed within RC_OVERRIDE_TIME
    ardu.run(20.0, every=lambda t: ap.manual_control(255, 0.5, t))
    assert ap.state.z_m == pytest.approx(z0, abs=0.5)
    ardu.run(10.0, every=lambda t: ap.manual_control(254, 0.5, t))  # not our GCS: no stick
    assert ap.state.z_m < z0 - 10.0


def test_ardupilot_guided_holds_its_target_without_rc(ardu: Sim) -> None:
    _airborne_ardupilot(ardu)
    ap = ardu.ap
    z0 = ap.state.z_m
    ardu.run(30.0)
    assert ap.mode is Mode.GUIDED
    assert ap.state.z_m == pytest.approx(z0, abs=0.3)
