"""What the ArduPilot flavour sends as ArduCopter does (ArduCopter/GCS_Mavlink.cpp), no sockets.

HEARTBEAT system_status (STANDBY while landed, ACTIVE in the air, CRITICAL on any
failsafe), the EXTRA3 / EXTENDED_STATUS messages (SYSTEM_TIME, EKF_STATUS_REPORT,
NAV_CONTROLLER_OUTPUT) a REQUEST_DATA_STREAM switches on, GPS_GLOBAL_ORIGIN, the answer
to AUTOPILOT_VERSION_REQUEST and the banner before a parameter download.
"""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.simkit import GROUND_M, ORIGIN, make_sim
from test_mavlink_face import Gcs, send

from vehicle_sim.flavours import ARDUPILOT, PX4, Mode
from vehicle_sim.intents import ACCEPTED, Command, Faults
from vehicle_sim.mavlink_face import MavlinkFace

STANDBY, ACTIVE, CRITICAL = 3, 4, 5


def heartbeat(face: MavlinkFace, gcs: Gcs, now_s: float):
    face.ap.changed = True  # a heartbeat on this tick
    return next(m for m in gcs.decode(face.tick(now_s, 0.0)) if m.get_type() == "HEARTBEAT")


def fly(face: MavlinkFace, seconds: float, start_s: float) -> float:
    t = start_s
    while t < start_s + seconds:
        t += 0.05
        face.ap.step(0.05, t)
    return t


def test_ardupilot_status_is_standby_while_landed_and_active_in_the_air() -> None:
    face = MavlinkFace(make_sim(ARDUPILOT).ap)
    gcs, ap = Gcs(), face.ap
    assert heartbeat(face, gcs, 0.0).system_status == STANDBY
    assert ap.set_mode(Mode.GUIDED, 0.0) == ACCEPTED
    assert ap.command(Command(400, 1.0), 0.0) == ACCEPTED
    on_ground = heartbeat(face, gcs, 0.1)
    assert on_ground.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert on_ground.system_status == STANDBY  # armed, but land_complete
    assert ap.command(Command(22, p7=10.0), 0.1) == ACCEPTED
    t = fly(face, 10.0, 0.1)
    assert not ap.state.on_ground
    assert heartbeat(face, gcs, t).system_status == ACTIVE


def test_ardupilot_any_failsafe_is_critical_the_battery_included() -> None:
    face = MavlinkFace(make_sim(ARDUPILOT).ap)
    gcs, ap = Gcs(), face.ap
    ap.params.set("BATT_LOW_MAH", 4000.0)  # 5000 mAh pack at 50 %: below the low mark
    ap.force_battery(0.5)
    ap.check_failsafes(1.0)
    assert "battery_low" in ap.fs_memory.active
    assert heartbeat(face, gcs, 1.0).system_status == CRITICAL


def test_px4_status_is_active_whenever_armed() -> None:
    face = MavlinkFace(make_sim(PX4).ap)
    gcs, ap = Gcs(), face.ap
    assert ap.command(Command(400, 1.0), 0.0) == ACCEPTED
    assert heartbeat(face, gcs, 0.1).system_status == ACTIVE


def stream_types(face: MavlinkFace, gcs: Gcs, start_s: float, seconds: float) -> list[str]:
    kinds = []
    for k in range(1, round(seconds / 0.05) + 1):
        kinds += [m.get_type() for m in gcs.decode(face.tick(start_s + k * 0.05, 0.0))]
    return kinds


def test_extra3_and_extended_status_bring_ardupilot_only_messages() -> None:
    ardu, px4 = MavlinkFace(make_sim(ARDUPILOT).ap), MavlinkFace(make_sim(PX4).ap)
    gcs = Gcs()
    for face in (ardu, px4):
        assert "EKF_STATUS_REPORT" not in stream_types(face, gcs, 0.0, 2.0)  # off until asked
        for stream in (2, 12):  # EXTENDED_STATUS, EXTRA3 at 4 Hz
            send(face, gcs, mavlink.MAVLink_request_data_stream_message(1, 1, stream, 4, 1), 2.0)
    kinds = stream_types(ardu, gcs, 2.0, 5.0)
    for name in ("SYSTEM_TIME", "EKF_STATUS_REPORT", "NAV_CONTROLLER_OUTPUT", "SYS_STATUS"):
        assert kinds.count(name) == pytest.approx(20, abs=1), name  # 4 Hz for 5 s
    kinds = stream_types(px4, gcs, 2.0, 5.0)
    assert kinds.count("SYSTEM_TIME") == pytest.approx(20, abs=1)
    assert "EKF_STATUS_REPORT" not in kinds
    assert "NAV_CONTROLLER_OUTPUT" not in kinds


def test_ekf_flags_and_system_time_follow_the_gps_fix() -> None:
    good = MavlinkFace(make_sim(ARDUPILOT).ap, boot_unix_s=1_700_000_000.0)
    bad = MavlinkFace(make_sim(ARDUPILOT, Faults(no_gps=True)).ap, boot_unix_s=1_700_000_000.0)
    gcs = Gcs()
    for face in (good, bad):
        send(face, gcs, mavlink.MAVLink_request_data_stream_message(1, 1, 12, 1, 1), 0.0)
    by_good = {m.get_type(): m for m in gcs.decode(good.tick(2.5, 0.0))}
    by_bad = {m.get_type(): m for m in gcs.decode(bad.tick(2.5, 0.0))}
    assert by_good["EKF_STATUS_REPORT"].flags == 0x37F  # as a real ArduCopter with 3D fix
    assert by_bad["EKF_STATUS_REPORT"].flags & mavlink.EKF_CONST_POS_MODE
    assert not by_bad["EKF_STATUS_REPORT"].flags & mavlink.EKF_POS_HORIZ_ABS
    assert by_good["SYSTEM_TIME"].time_unix_usec == 1_700_000_002_500_000
    assert by_good["SYSTEM_TIME"].time_boot_ms == 2500
    assert by_bad["SYSTEM_TIME"].time_unix_usec == 0  # no GPS time without a fix


def test_nav_controller_output_reports_distance_and_bearing_to_the_target() -> None:
    sim = make_sim(ARDUPILOT)
    face, gcs, ap = MavlinkFace(sim.ap), Gcs(), sim.ap
    ap.set_mode(Mode.GUIDED, 0.0)
    ap.command(Command(400, 1.0), 0.0)
    ap.command(Command(22, p7=10.0), 0.0)
    sim.run(15.0)
    # a target 100 m east at the same height
    lat, lon, _ = ap.frame.to_geodetic(ap.state.x_m + 100.0, ap.state.y_m, ap.state.z_m)
    target = mavlink.MAVLink_set_position_target_global_int_message(
        0, 1, 1, 6, 0b110111111000, round(lat * 1e7), round(lon * 1e7), 10.0,
        0, 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip
    send(face, gcs, target, sim.t_s)
    sim.run(0.1)
    request = mavlink.MAVLink_command_long_message(1, 1, 512, 0, 62, 0, 0, 0, 0, 0, 0)
    ack, nav = send(face, gcs, request, sim.t_s)
    assert (ack.result, nav.get_type()) == (ACCEPTED, "NAV_CONTROLLER_OUTPUT")
    assert 95 <= nav.wp_dist <= 100
    assert nav.target_bearing == 90  # east
    assert abs(nav.alt_error) < 0.5


def test_gps_global_origin_at_boot_and_on_request() -> None:
    face = MavlinkFace(make_sim(ARDUPILOT).ap)
    gcs = Gcs()
    first = gcs.decode(face.tick(0.0, 0.0))
    origin = next(m for m in first if m.get_type() == "GPS_GLOBAL_ORIGIN")
    assert origin.latitude == round(ORIGIN.lat_deg * 1e7)
    assert origin.altitude == round(GROUND_M * 1000)
    replies = send(
        face, gcs, mavlink.MAVLink_command_long_message(1, 1, 512, 0, 49, 0, 0, 0, 0, 0, 0)
    )
    assert [m.get_type() for m in replies] == ["COMMAND_ACK", "GPS_GLOBAL_ORIGIN"]
    no_gps = MavlinkFace(make_sim(ARDUPILOT, Faults(no_gps=True)).ap)
    replies = send(
        no_gps, gcs, mavlink.MAVLink_command_long_message(1, 1, 512, 0, 49, 0, 0, 0, 0, 0, 0)
    )
    assert replies[0].result == mavlink.MAV_RESULT_FAILED


def test_autopilot_version_request_and_banner_are_ardupilot_only() -> None:
    gcs = Gcs()
    ardu, px4 = MavlinkFace(make_sim(ARDUPILOT).ap), MavlinkFace(make_sim(PX4).ap)
    request = mavlink.MAVLink_autopilot_version_request_message(1, 1)
    version = send(ardu, gcs, request)
    assert [m.get_type() for m in version] == ["AUTOPILOT_VERSION"]
    assert version[0].flight_sw_version >> 24 == 4
    assert send(px4, gcs, request) == []
    params = send(ardu, gcs, mavlink.MAVLink_param_request_list_message(1, 1))
    assert [m.text for m in params[:2]] == ["ArduCopter V4.5.0 (5eed0001)", "Frame: QUAD/X"]
    assert all(m.get_type() == "PARAM_VALUE" for m in params[2:])
    assert send(px4, gcs, mavlink.MAVLink_param_request_list_message(1, 1))[0].get_type() == (
        "PARAM_VALUE"
    )
    assert math.isfinite(params[2].param_value)
