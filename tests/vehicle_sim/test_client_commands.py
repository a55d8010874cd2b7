"""What users of MAVSDK and MAVProxy send, as the firmware answers it (issue 14, point 5).

pymavlink is the client; each test names the firmware source it follows. The vehicle runs
on a virtual clock (simkit), its MAVLink face takes the encoded bytes."""

from __future__ import annotations

import itertools
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.simkit import ORIGIN, Sim, make_sim
from test_mavlink_face import Gcs, send

from vehicle_sim.flavours import ARDUPILOT, PX4, Mode
from vehicle_sim.intents import Command
from vehicle_sim.mavlink_face import MavlinkFace

MAV_CMD_DO_REPOSITION, MAV_CMD_NAV_TAKEOFF, MAV_CMD_ARM = 192, 22, 400
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
REL = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def flying(flavour, alt_m: float = 20.0) -> tuple[Sim, MavlinkFace]:
    """A vehicle of ``flavour`` hovering ``alt_m`` above home, in GUIDED (ArduPilot) or
    Hold (PX4), and its face."""
    sim = make_sim(flavour)
    ap = sim.ap
    if flavour is ARDUPILOT:
        assert ap.set_mode(Mode.GUIDED, sim.t_s) == 0
        assert ap.command(Command(MAV_CMD_ARM, 1.0), sim.t_s) == 0
        assert ap.command(Command(MAV_CMD_NAV_TAKEOFF, p7=alt_m), sim.t_s) == 0
    else:
        ap.params.set("MIS_TAKEOFF_ALT", alt_m)
        assert ap.set_mode(Mode.TAKEOFF, sim.t_s) == 0
        assert ap.command(Command(MAV_CMD_ARM, 1.0), sim.t_s) == 0
    sim.run_until(lambda: ap.state.z_m - ap.home_z() >= alt_m - 0.5, 60.0)
    sim.run(5.0)
    return sim, MavlinkFace(ap)


def offset(north_m: float, east_m: float) -> tuple[int, int]:
    """lat, lon (degE7) of a point this far from the simulator's origin."""
    lat = ORIGIN.lat_deg + math.degrees(north_m / 6378137.0)
    lon = ORIGIN.lon_deg + math.degrees(east_m / (6378137.0 * math.cos(math.radians(lat))))
    return round(lat * 1e7), round(lon * 1e7)


def reposition(sim: Sim, face: MavlinkFace, where: tuple[int, int], *, yaw: float) -> list[int]:
    """DO_REPOSITION as MAVSDK's goto_location sends it (COMMAND_INT, 20 m above home, the
    mode changed if needed: param2 bit 0); -> the COMMAND_ACK results."""
    cmd = mavlink.MAVLink_command_int_message(1, 1, REL, MAV_CMD_DO_REPOSITION, 0, 0, -1.0, 1,
                                              0, yaw, *where, 20.0)  # fmt: skip
    return [m.result for m in send(face, Gcs(), cmd, sim.t_s) if m.get_type() == "COMMAND_ACK"]


@pytest.mark.parametrize("flavour", [PX4, ARDUPILOT])
def test_a_ping_request_is_answered_to_its_sender(flavour) -> None:
    # PX4 MavlinkReceiver::handle_message_ping, ArduPilot GCS_MAVLINK::handle_ping: a PING
    # to system 0 component 0 is a request, echoed with the asker as its target
    face = MavlinkFace(make_sim(flavour).ap)
    gcs = Gcs()
    answers = send(face, gcs, mavlink.MAVLink_ping_message(123456789, 42, 0, 0))
    pings = [m for m in answers if m.get_type() == "PING"]
    assert len(pings) == 1
    p = pings[0]
    assert (p.time_usec, p.seq, p.target_system, p.target_component) == (123456789, 42, 255, 190)
    assert p.get_srcSystem() == 1
    # an answer (to someone else's ping) is not a request: no reply
    assert send(face, gcs, mavlink.MAVLink_ping_message(5, 43, 255, 190)) == []
    assert face.stats.unhandled == 0


def test_px4_reads_do_reposition_yaw_in_radians() -> None:
    # Navigator (navigator_main.cpp): rep->current.yaw = cmd.param4, a position setpoint's
    # yaw in radians; MAVSDK's goto_location sends to_rad_from_deg(yaw_deg)
    sim, face = flying(PX4)
    assert reposition(sim, face, offset(30.0, 0.0), yaw=math.pi / 2) == [0]
    sim.run(20.0)
    ap = sim.ap
    assert math.degrees(ap.state.yaw_rad) == pytest.approx(90.0, abs=1.0)  # east
    assert ap.state.y_m - 0.0 == pytest.approx(30.0, abs=1.0)  # north of home


def test_ardupilot_ignores_do_reposition_yaw() -> None:
    # GCS_MAVLINK_Copter::handle_command_int_do_reposition sets a GUIDED destination only
    sim, face = flying(ARDUPILOT)
    heading = sim.ap.state.yaw_rad
    assert reposition(sim, face, offset(0.0, 0.5), yaw=math.pi / 2) == [0]
    sim.run(10.0)
    assert sim.ap.state.yaw_rad == pytest.approx(heading, abs=0.02)


@pytest.mark.parametrize("as_int", [True, False])
def test_ardupilot_takes_a_mission_item_with_current_2_as_a_guided_goto(as_int: bool) -> None:
    # GCS_MAVLINK::handle_mission_item: current == 2 is "a guided mode waypoint, not for
    # the mission" (MAVProxy's `guided LAT LON ALT`), taken by handle_guided_request only
    # in GUIDED and answered MISSION_ACK
    sim, face = flying(ARDUPILOT)
    ap, gcs = sim.ap, Gcs()
    lat, lon = offset(40.0, -30.0)
    if as_int:
        item = mavlink.MAVLink_mission_item_int_message(1, 1, 0, REL, 16, 2, 1, 0, 0, 0, 0,
                                                        lat, lon, 25.0)  # fmt: skip
    else:
        item = mavlink.MAVLink_mission_item_message(1, 1, 0, 3, 16, 2, 1, 0, 0, 0, 0,
                                                    lat / 1e7, lon / 1e7, 25.0)  # fmt: skip
    acks = [m for m in send(face, gcs, item, sim.t_s) if m.get_type() == "MISSION_ACK"]
    assert [(a.type, a.target_system, a.target_component) for a in acks] == [(0, 255, 190)]
    sim.run(25.0)
    assert (ap.state.x_m, ap.state.y_m) == pytest.approx((-30.0, 40.0), abs=1.0)
    assert ap.state.z_m - ap.home_z() == pytest.approx(25.0, abs=0.5)
    assert ap.mission == ()  # not a mission upload
    # in LOITER it is refused (MAV_MISSION_ERROR) and the vehicle does not move off
    assert ap.set_mode(Mode.HOLD, sim.t_s) == 0
    here = (ap.state.x_m, ap.state.y_m)
    acks = [m for m in send(face, gcs, item, sim.t_s) if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [1]
    sim.run(3.0, every=lambda t: ap.manual_control(255, 0.5, t))
    assert (ap.state.x_m, ap.state.y_m) == pytest.approx(here, abs=1.0)


def test_px4_starts_a_ground_mission_with_a_vertical_takeoff() -> None:
    # Mission::do_need_vertical_takeoff (navigator/mission.cpp): landed with a waypoint
    # first, PX4 climbs straight up to its altitude (at least MIS_TAKEOFF_ALT) before
    # heading for it
    sim = make_sim(PX4)
    ap, gcs = sim.ap, Gcs()
    face = MavlinkFace(ap)
    lat, lon = offset(0.0, 200.0)
    item = mavlink.MAVLink_mission_item_int_message(1, 1, 0, REL, 16, 0, 1, 0, 0, 0, 0,
                                                    lat, lon, 30.0)  # fmt: skip
    send(face, gcs, mavlink.MAVLink_mission_count_message(1, 1, 1, 0), sim.t_s)
    acks = [m for m in send(face, gcs, item, sim.t_s) if m.get_type() == "MISSION_ACK"]
    assert [a.type for a in acks] == [0]
    assert ap.set_mode(Mode.MISSION, sim.t_s) == 0
    assert ap.command(Command(MAV_CMD_ARM, 1.0), sim.t_s) == 0
    path: list[tuple[float, float, float]] = []
    sim.run(60.0, every=lambda t: path.append((ap.state.x_m, ap.state.y_m, ap.state.z_m)))
    home_z = ap.home_z()
    climbing = [p for p in path if p[2] - home_z < 29.0]
    assert climbing
    assert max(abs(x) for x, _, _ in climbing) < 1.0  # straight up, not diagonally
    # then the waypoint, reached within NAV_ACC_RAD, where PX4 holds once the mission is done
    assert math.hypot(ap.state.x_m - 200.0, ap.state.y_m) <= ap.params["NAV_ACC_RAD"] + 0.5
    assert ap.state.z_m - home_z == pytest.approx(30.0, abs=1.0)


@pytest.mark.parametrize("radius_m", [30.0, -30.0])
def test_px4_do_orbit_circles_the_centre_in_its_orbit_mode(radius_m: float) -> None:
    # Commander: DO_ORBIT switches to POSCTL.ORBIT (HEARTBEAT main mode 3, sub mode 1,
    # px4_custom_mode.h), FlightTaskOrbit flies it: param1 the radius, its sign the
    # direction (positive clockwise), param2 the tangential speed, param3 the yaw
    # behaviour (0: front to the centre), x/y the centre, z AMSL whatever the frame says
    sim, face = flying(PX4)
    ap, gcs = sim.ap, Gcs()
    lat, lon = offset(0.0, 50.0)
    amsl = ap.state.z_m + ORIGIN.alt_m + 5.0
    cmd = mavlink.MAVLink_command_int_message(1, 1, REL, 34, 0, 0, radius_m, 5.0, 0, math.nan,
                                              lat, lon, amsl)  # fmt: skip
    acks = [m for m in send(face, gcs, cmd, sim.t_s) if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(34, 0)]
    sim.run(40.0)  # out to the circle
    bearings, dists = [], []

    def sample(t: float) -> None:
        dx, dy = ap.state.x_m - 50.0, ap.state.y_m
        bearings.append(math.atan2(dx, dy))
        dists.append(math.hypot(dx, dy))

    sim.run(20.0, every=sample)
    assert max(abs(d - 30.0) for d in dists) < 2.0
    turned = sum((b1 - b0 + math.pi) % (2 * math.pi) - math.pi
                 for b0, b1 in itertools.pairwise(bearings))  # fmt: skip
    assert math.copysign(1.0, turned) == math.copysign(1.0, radius_m)  # clockwise if positive
    assert abs(turned) * 30.0 / 20.0 == pytest.approx(5.0, rel=0.1)  # 5 m/s along the circle
    assert ap.state.z_m + ORIGIN.alt_m == pytest.approx(amsl, abs=0.5)
    to_centre = math.atan2(50.0 - ap.state.x_m, -ap.state.y_m) % (2 * math.pi)
    assert abs((ap.state.yaw_rad - to_centre + math.pi) % (2 * math.pi) - math.pi) < 0.1
    hb = next(m for m in gcs.decode(face.tick(sim.t_s, 0.0)) if m.get_type() == "HEARTBEAT")
    assert ((hb.custom_mode >> 16) & 0xFF, hb.custom_mode >> 24) == (3, 1)


def test_do_orbit_on_the_ground_is_refused_and_ardupilot_copter_does_not_know_it() -> None:
    ap = make_sim(PX4).ap
    assert ap.command(Command(34, 30.0, 5.0), 0.0) == 1  # TEMPORARILY_REJECTED: not flying
    assert ap.mode is not Mode.ORBIT
    # ArduCopter 4.6's GCS_MAVLINK_Copter has no MAV_CMD_DO_ORBIT (its CIRCLE mode takes
    # no command: support in GUIDED is ArduPilot/ardupilot pull request 32434, not merged)
    sim, _ = flying(ARDUPILOT)
    assert sim.ap.command(Command(34, 30.0, 5.0), sim.t_s) == 3  # UNSUPPORTED, as ArduCopter


def test_px4_takes_a_mavlink_joystick_in_posctl_and_loses_it_to_its_failsafe() -> None:
    # MavlinkReceiver::handle_message_manual_control: MANUAL_CONTROL for this system or
    # any (target 0) is manual control input, z 0..1000 read as throttle -1..1; ManualControl
    # takes it while COM_RC_IN_MODE admits MAVLink (default 3) and calls it lost after
    # COM_RC_LOSS_T; FlightTaskManualAltitude climbs beyond MPC_HOLD_DZ, up to
    # MPC_Z_VEL_MAX_UP; the failsafe framework then holds for COM_FAIL_ACT_T and does
    # NAV_RCL_ACT (2: Return)
    sim, face = flying(PX4)
    ap, gcs = sim.ap, Gcs()

    def stick(z: int, target: int = 1) -> None:
        send(face, gcs, mavlink.MAVLink_manual_control_message(target, 0, 0, z, 0, 0), sim.t_s)

    assert ap.set_mode(Mode.POSCTL, sim.t_s) != 0  # no stick yet: "no RC"
    assert any("no RC" in text for text in sim.texts())
    stick(500)
    assert ap.set_mode(Mode.POSCTL, sim.t_s) == 0
    z0, here = ap.state.z_m, (ap.state.x_m, ap.state.y_m)
    sim.run(10.0, every=lambda t: stick(500, target=0))  # centred, broadcast: holds
    assert ap.mode is Mode.POSCTL
    assert ap.state.z_m == pytest.approx(z0, abs=0.3)
    assert (ap.state.x_m, ap.state.y_m) == pytest.approx(here, abs=1.0)
    sim.run(5.0, every=lambda t: stick(1000))  # full up: MPC_Z_VEL_MAX_UP
    assert ap.state.vz_mps == pytest.approx(ap.params["MPC_Z_VEL_MAX_UP"], abs=0.2)
    assert ap.mode is Mode.POSCTL
    sim.run(7.0, every=lambda t: stick(1000, target=7))  # for another system: no stick
    assert ap.mode is Mode.RTL  # lost after COM_RC_LOSS_T, Return after the hold delay
    assert any("manual control lost" in text for text in sim.texts())
    # a vehicle told to take RC only ignores the joystick
    ap.params.set("COM_RC_IN_MODE", 0)
    stick(500)
    assert ap.set_mode(Mode.ALTCTL, sim.t_s) != 0
    ap.params.set("COM_RC_IN_MODE", 3)
    stick(500)
    assert ap.set_mode(Mode.ALTCTL, sim.t_s) == 0
    # a reposition from ALTCTL is the operator's choice of Hold: the joystick may go
    assert reposition(sim, face, offset(0.0, 0.0), yaw=math.nan) == [0]
    sim.run(8.0)
    assert ap.mode is Mode.HOLD


def _attitude(yaw_deg: float, pitch_deg: float) -> list[float]:
    """The quaternion (w, x, y, z; NED to body FRD) of a heading and a pitch, level roll."""
    cy, sy = math.cos(math.radians(yaw_deg) / 2), math.sin(math.radians(yaw_deg) / 2)
    cp, sp = math.cos(math.radians(pitch_deg) / 2), math.sin(math.radians(pitch_deg) / 2)
    return [cp * cy, -sp * sy, sp * cy, cp * sy]


def test_px4_offboard_flies_attitude_and_thrust_targets() -> None:
    # MavlinkReceiver::handle_message_set_attitude_target: in OFFBOARD a SET_ATTITUDE_TARGET
    # stream (attitude quaternion NED -> body, thrust 0..1) controls attitude and thrust and
    # keeps offboard alive like a position stream (COM_OF_LOSS_T); MPC_THR_HOVER is the
    # thrust that holds a hover. A point mass flies the acceleration they mean.
    sim, face = flying(PX4)
    ap, gcs = sim.ap, Gcs()
    hover = ap.params["MPC_THR_HOVER"]

    def target(yaw_deg: float, pitch_deg: float, thrust: float, mask: int = 0) -> None:
        msg = mavlink.MAVLink_set_attitude_target_message(
            0, 1, 1, mask, _attitude(yaw_deg, pitch_deg), 0, 0, 0, thrust
        )
        send(face, gcs, msg, sim.t_s)

    target(90.0, 0.0, hover)
    assert ap.set_mode(Mode.OFFBOARD, sim.t_s) == 0
    z0 = ap.state.z_m
    sim.run(5.0, every=lambda t: target(90.0, 0.0, hover))  # level at hover thrust
    assert ap.mode is Mode.OFFBOARD
    assert ap.state.z_m == pytest.approx(z0, abs=0.3)
    assert math.hypot(ap.state.vx_mps, ap.state.vy_mps) < 0.2
    assert math.degrees(ap.state.yaw_rad) == pytest.approx(90.0, abs=3.0)  # facing east
    # nose down 10 degrees facing east, thrust raised to keep the height: g tan(10 deg)
    # east, about 1.73 m/s2
    tilt = math.radians(10.0)
    sim.run(3.0, every=lambda t: target(90.0, -10.0, hover / math.cos(tilt)))
    assert ap.state.vx_mps == pytest.approx(3.0 * 9.80665 * math.tan(tilt), abs=0.5)
    assert abs(ap.state.vy_mps) < 0.3
    assert abs(ap.state.vz_mps) < 0.3
    # level with 20 % more than hover thrust: climbs at 0.2 g
    sim.run(1.0, every=lambda t: target(90.0, 0.0, hover * 1.2))
    assert ap.state.vz_mps == pytest.approx(0.2 * 9.80665, abs=0.4)
    # body rates alone (attitude ignored, bit 7) are refused and keep nothing alive
    refused = face.stats.rejected_setpoints
    sim.run(3.0, every=lambda t: target(90.0, 0.0, hover, mask=128))
    assert face.stats.rejected_setpoints > refused
    assert ap.mode is Mode.HOLD  # offboard lost after COM_OF_LOSS_T


def test_ardupilot_flavour_does_not_take_attitude_targets() -> None:
    sim, face = flying(ARDUPILOT)
    ap, gcs = sim.ap, Gcs()
    here = (ap.state.x_m, ap.state.y_m, ap.state.z_m)
    msg = mavlink.MAVLink_set_attitude_target_message(0, 1, 1, 0, _attitude(0, -20), 0, 0, 0, 1.0)
    sim.run(3.0, every=lambda t: send(face, gcs, msg, t))
    assert face.stats.unhandled > 0
    assert (ap.state.x_m, ap.state.y_m, ap.state.z_m) == pytest.approx(here, abs=0.5)
