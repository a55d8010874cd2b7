"""pymavlink flies three vehicles at once, as the ground station will: GLOBAL_INT targets."""

from __future__ import annotations

import math
import time

import pytest
from pymavlink import mavutil

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(120)]
SPEEDUP = 5.0
# north, east offsets (m) and height above home of each vehicle's target
TARGETS = {1: (30.0, 10.0, 15.0), 2: (-20.0, 25.0, 20.0), 3: (5.0, -35.0, 12.0)}


def offset_deg(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    r = 6378137.0
    return (lat + math.degrees(north_m / r),
            lon + math.degrees(east_m / (r * math.cos(math.radians(lat)))))  # fmt: skip


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    r = 6378137.0
    dn = math.radians(lat2 - lat1) * r
    de = math.radians(lon2 - lon1) * r * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


class Vehicle:
    def __init__(self, sysid: int, port: int) -> None:
        self.sysid = sysid
        self.link = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
            dialect="ardupilotmega",
        )  # fmt: skip
        self.msgs: dict[str, object] = {}
        self.acks: dict[int, int] = {}
        self.phase = "connect"
        self.target: tuple[int, int, float] | None = None
        self.home: tuple[float, float, float] | None = None
        self.sysids: set[int] = set()

    def pump(self) -> None:
        while (m := self.link.recv_match(blocking=False)) is not None:
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            self.sysids.add(m.get_srcSystem())
            self.msgs[kind] = m
            if kind == "COMMAND_ACK":
                self.acks[m.command] = m.result

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.acks.pop(command, None)
        self.link.mav.command_long_send(self.sysid, 1, command, 0, *p)

    def heartbeat(self) -> None:
        self.link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                     mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # fmt: skip

    def setpoint(self) -> None:
        assert self.target is not None
        lat, lon, alt = self.target
        frame = 5 if self.sysid == 3 else 6  # GLOBAL_INT (AMSL) or GLOBAL_RELATIVE_ALT_INT
        mask = 0b110111111000  # position only
        self.link.mav.set_position_target_global_int_send(
            0, self.sysid, 1, frame, mask, lat, lon, alt, 0, 0, 0, 0, 0, 0, 0, 0
        )

    def position(self) -> tuple[float, float, float] | None:
        gpi = self.msgs.get("GLOBAL_POSITION_INT")
        if gpi is None:
            return None
        return gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.relative_alt * 1e-3


def step_px4(v: Vehicle) -> None:
    if v.phase == "connect" and v.home is not None:
        v.phase = "offboard"
    if v.target is not None:
        v.setpoint()  # PX4: setpoints stream before and during OFFBOARD
    if v.phase == "offboard":
        if v.acks.get(176) == 0:
            v.phase = "arm"
        elif 176 not in v.acks:
            v.command(176, 1, 6, 0)
    elif v.phase == "arm":
        if v.acks.get(400) == 0:
            v.phase = "fly"
        elif 400 not in v.acks:
            v.command(400, 1)


def step_ardupilot(v: Vehicle) -> None:
    if v.sysids and "GLOBAL_POSITION_INT" not in v.msgs:
        # ArduCopter streams nothing until asked (SRn_* = 0): every stream at 10 Hz, as
        # MAVProxy asks with REQUEST_DATA_STREAM, and the home by MAV_CMD_REQUEST_MESSAGE
        # (once the vehicle has been heard: udpin knows no address to send to before)
        v.link.mav.request_data_stream_send(v.sysid, 1, 0, 10, 1)
        if v.home is None and 512 not in v.acks:
            v.command(512, 242)
    if v.phase == "connect" and v.home is not None:
        v.phase = "guided"
    if v.phase == "guided":
        if v.acks.get(176) == 0:
            v.phase = "arm"
        elif 176 not in v.acks:
            v.command(176, 1, 4)
    elif v.phase == "arm":
        if v.acks.get(400) == 0:
            v.phase = "takeoff"
        elif 400 not in v.acks:
            v.command(400, 1)
    elif v.phase == "takeoff":
        if v.acks.get(22) == 0:
            v.phase = "climb"
        elif 22 not in v.acks:
            v.command(22, 0, 0, 0, 0, 0, 0, 10.0)  # ArduCopter: param7 above home
    elif v.phase == "climb":
        pos = v.position()
        if pos is not None and pos[2] > 9.5:
            v.phase = "fly"
    if v.phase == "fly":
        v.setpoint()  # ArduCopter: GUIDED and armed, then targets are taken


@pytest.mark.parametrize("flavor", ["px4", "ardupilot"])
def test_three_vehicles_reach_their_own_targets(fleet_factory, flavor: str) -> None:
    fleet = fleet_factory("--flavor", flavor, "--speedup", str(SPEEDUP), count=3)
    vehicles = [Vehicle(sysid, fleet.base_port + sysid - 1) for sysid in (1, 2, 3)]
    step = step_px4 if flavor == "px4" else step_ardupilot
    reached: dict[int, float] = {}
    deadline = time.monotonic() + 60
    try:
        while len(reached) < 3:
            assert time.monotonic() < deadline, f"reached only {sorted(reached)}: " + str(
                [(v.sysid, v.phase, v.position()) for v in vehicles]
            )
            for v in vehicles:
                v.pump()
                v.heartbeat()  # 20 Hz wall = 4 Hz simulated, above FS_GCS's need
                home = v.msgs.get("HOME_POSITION")
                if v.home is None and home is not None:
                    v.home = (home.latitude * 1e-7, home.longitude * 1e-7,
                              home.altitude * 1e-3)  # fmt: skip
                    north, east, up = TARGETS[v.sysid]
                    lat, lon = offset_deg(v.home[0], v.home[1], north, east)
                    alt = up if v.sysid != 3 else v.home[2] + up
                    v.target = (round(lat * 1e7), round(lon * 1e7), alt)
                step(v)
                pos = v.position()
                if v.target is not None and pos is not None and v.phase == "fly":
                    tl, tn, _ = v.target
                    horizontal = distance_m(pos[0], pos[1], tl * 1e-7, tn * 1e-7)
                    vertical = abs(pos[2] - TARGETS[v.sysid][2])
                    if math.hypot(horizontal, vertical) < 2.0:
                        reached[v.sysid] = math.hypot(horizontal, vertical)
            time.sleep(0.05)
    finally:
        for v in vehicles:
            v.link.close()
    for v in vehicles:
        assert v.sysids == {v.sysid}  # each port carries its own vehicle only
    for sysid in (1, 2, 3):
        status = fleet.status(sysid)
        assert status["armed"]
        assert not status["crashed"]
    assert fleet.stop() == 0
