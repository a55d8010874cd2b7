"""Our ArduPilot flavour against what real ArduPilot autopilots sent (../shared/data/tlogs).

Two real ArduCopter 3.5.7 flights (Mission Planner over a SiK radio) and an ArduPlane
3.10 QuadPlane SITL log are read with ``TlogReader``. A live ``skyrelay sim --flavor
ardupilot`` vehicle is flown at a high speedup through the modes the logs use (STABILIZE,
LOITER and AUTO, on the ground and in the air, plus GUIDED and RTL) by a pymavlink ground
station that sends what the real one sent (Mission Planner's REQUEST_DATA_STREAM rates,
taken from the log; then every stream at 4 Hz, MAVProxy's default, for the SITL log),
and its traffic, captured as a tlog in simulated time, is read back the same way.

Compared: HEARTBEAT type, autopilot, MAVLink version, base_mode flags and system_status
per (mode, armed, on the ground or in the air), the custom_mode numbers of the modes
both use (and of every mode we have, against pymavlink's ArduCopter table), which
messages the vehicle sends and how often, SYS_STATUS sensor bits, AUTOPILOT_VERSION
capability bits and the GPS accuracy (ours with ``--gps-noise 1.5``). Every difference
is printed; the test fails on any that ALLOWED does not explain.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from statistics import median

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.tlog import TlogReader, TlogWriter
from vehicle_sim.flavours import ARDUPILOT

pytestmark = [pytest.mark.integration, pytest.mark.heavy, pytest.mark.timeout(240)]
LOGS = {
    "phoenix_2018-09-17_16-44-06.tlog": "copter",
    "phoenix_2018-09-25_15-36-53.tlog": "copter",
    "uavlogviewer_vtol.tlog": "plane",
}
SPEEDUP = 20.0
EPOCH_US = 1_700_000_000_000_000  # our capture's timestamps: this + simulated microseconds
NOMINAL = {3: "STANDBY", 4: "ACTIVE"}
RATE_WINDOW_S = 10.0  # rates are counted over windows this long (log/simulated time)
# real rate / ours for the same request: Mission Planner's SiK radio link slowed every
# stream to about 1 Hz (ArduPilot's stream slowdown), never faster; SITL had no radio
RATE_RATIO = {"copter": (0.2, 1.25), "plane": (0.8, 1.25)}
# (what, item) -> why the difference is intended; "KIND:what" entries apply to the logs
# of that kind only, and "*" matches any item
ALLOWED = {
    ("plane:heartbeat.type", "*"): "the SITL log is an ArduPlane QuadPlane; we are a copter",
    ("plane:mode_number", "*"): "ArduPlane numbers its modes differently (GUIDED 15)",
    ("plane:mode_only_real", "*"): "plane and QuadPlane modes (QLOITER, QLAND, CIRCLE)",
    ("only_real", "AHRS"): "ArduPilot's DCM/EKF internals are not simulated",
    ("only_real", "AHRS2"): "as AHRS",
    ("only_real", "AHRS3"): "as AHRS",
    ("only_real", "RAW_IMU"): "raw sensors are not simulated",
    ("only_real", "SCALED_IMU2"): "raw sensors are not simulated",
    ("only_real", "SCALED_IMU3"): "raw sensors are not simulated",
    ("only_real", "SCALED_PRESSURE"): "raw sensors are not simulated",
    ("only_real", "SCALED_PRESSURE2"): "raw sensors are not simulated",
    ("only_real", "SENSOR_OFFSETS"): "raw sensors are not simulated",
    ("only_real", "VIBRATION"): "raw sensors are not simulated",
    ("only_real", "MAG_CAL_PROGRESS"): "no compass to calibrate",
    ("only_real", "MAG_CAL_REPORT"): "no compass to calibrate",
    ("only_real", "HWSTATUS"): "board health of a flight controller: no board simulated",
    ("only_real", "MEMINFO"): "board health of a flight controller: no board simulated",
    ("only_real", "POWER_STATUS"): "board health of a flight controller: no board simulated",
    ("only_real", "RC_CHANNELS"): "no RC receiver (ground stations fly the vehicles)",
    ("only_real", "RC_CHANNELS_RAW"): "no RC receiver",
    ("only_real", "SERVO_OUTPUT_RAW"): "no motor outputs are simulated",
    ("only_real", "TERRAIN_REQUEST"): "no terrain database fed by the GCS: the sim has its DEM",
    ("only_real", "TERRAIN_REPORT"): "no terrain database fed by the GCS: the sim has its DEM",
    ("only_real", "MISSION_REQUEST"): "we ask for mission items with MISSION_REQUEST_INT",
    ("only_real", "TIMESYNC"): "we answer TIMESYNC but do not start it",
    ("only_real", "SIMSTATE"): "ArduPilot SITL's own simulator state",
    ("only_real", "AIRSPEED_AUTOCAL"): "a plane's airspeed sensor",
    ("only_real", "WIND"): "ArduPlane's wind estimate",
    ("only_ours", "EXTENDED_SYS_STATE"): "ArduCopter 4.x sends it; the logs are 3.5.7 / 3.10",
    ("only_ours", "BATTERY_STATUS"): "ArduCopter 4.x sends it in EXTRA3 (3.5.7 did not)",
    ("only_ours", "POSITION_TARGET_LOCAL_NED"): "sent in GUIDED, which the logs never flew",
    ("only_ours", "POSITION_TARGET_GLOBAL_INT"): "ArduCopter 3.6+ (EXTENDED_STATUS)",
    ("only_ours", "MISSION_REQUEST_INT"): "we ask for mission items with MISSION_REQUEST_INT",
    ("only_ours", "COMMAND_ACK"): "our ground station sends more commands than theirs",
    ("sensor_only_real", "RC_RECEIVER"): "no RC receiver",
    ("sensor_only_real", "TERRAIN"): "no terrain database",
    ("sensor_only_real", "LOGGING"): "no onboard log",
    ("sensor_only_real", "DIFFERENTIAL_PRESSURE"): "a plane's airspeed sensor",
    ("sensor_only_real", "REVERSE_MOTOR"): "a plane's reverse thrust",
    ("sensor_only_ours", "BATTERY"): "ArduCopter 4.x reports the battery bit (3.5.7 did not)",
    ("sensor_only_ours", "PREARM_CHECK"): "ArduCopter 4.x reports its pre-arm state here",
    ("sensor_only_ours", "GEOFENCE"): "our FENCE_* parameters exist (the logs had none on)",
    ("capability_only_real", "SET_ATTITUDE_TARGET"): "not implemented: honest bits",
    ("capability_only_real", "TERRAIN"): "not implemented: honest bits",
    ("capability_only_real", "COMPASS_CALIBRATION"): "not implemented: honest bits",
    ("capability_only_ours", "MAVLINK2"): "ArduCopter 4.x sets it (3.5.7 did not)",
    ("capability_only_ours", "MISSION_FENCE"): "ArduCopter 4.x sets it (3.5.7 did not)",
    ("capability_only_ours", "MISSION_RALLY"): "ArduCopter 4.x sets it (3.5.7 did not)",
    ("capability_only_ours", "PARAM_ENCODE_C_CAST"): "ArduCopter 4.x sets it",
    ("plane:capability_only_ours", "SET_POSITION_TARGET_LOCAL_NED"): "ArduPlane has no "
    "local-NED targets; ArduCopter has (the copter logs set this bit)",
    ("plane:capability_only_ours", "FLIGHT_TERMINATION"): "ArduCopter sets it (the copter "
    "logs do); this ArduPlane SITL did not",
    ("copter:only_ours", "MISSION_COUNT"): "Mission Planner only uploaded; we also read the "
    "mission back, as a ground station checking an upload does",
    ("plane:only_real", "MISSION_ITEM"): "ArduPlane sent its mission in float items; we use INT",
    ("plane:only_ours", "MISSION_ITEM_REACHED"): "the SITL log flew no mission",
    ("plane:only_ours", "MISSION_ACK"): "the SITL log's GCS uploaded no mission",
    ("plane:only_ours", "GPS_GLOBAL_ORIGIN"): "ArduPlane 3.10 did not send it",
}


@dataclass
class Profile:
    """What one vehicle sent: HEARTBEAT encodings, modes, messages and their rates."""

    name: str
    kind: str  # copter | plane | ours
    types: Counter[int] = field(default_factory=Counter)
    autopilots: Counter[int] = field(default_factory=Counter)
    versions: Counter[int] = field(default_factory=Counter)
    base_modes: dict[tuple[str, bool, str], Counter[int]] = field(default_factory=dict)
    statuses: dict[tuple[str, bool, str], Counter[int]] = field(default_factory=dict)
    mode_numbers: dict[str, int] = field(default_factory=dict)
    times: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    sensors_present: int = 0
    capabilities: int | None = None
    eph_cm: list[int] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)

    def rate_hz(self, kind: str, window: tuple[float, float] | None = None) -> float:
        """The typical rate: the median over RATE_WINDOW_S windows that hold any message
        (within ``window``, log seconds), robust to bursts and to pauses."""
        t = np.array(self.times.get(kind, ()))
        if window is not None:
            t = t[(t >= window[0]) & (t < window[1])]
        if len(t) < 2:
            return 0.0
        edges = np.arange(t[0], t[-1], RATE_WINDOW_S)
        if len(edges) < 2:  # shorter than one window
            return (len(t) - 1) / max(t[-1] - t[0], 1e-9)
        counts, _ = np.histogram(t, edges)
        return float(np.median(counts[counts > 0]) / RATE_WINDOW_S)


def mode_name(kind: str, number: int) -> str:
    table = mavutil.mode_mapping_apm if kind == "plane" else mavutil.mode_mapping_acm
    return table.get(number, f"mode {number}")


def read_profile(path: Path, kind: str, name: str) -> Profile:
    prof = Profile(name, kind)
    rel_alt_m = 0.0
    for rec in TlogReader(path, decode="all"):
        m = rec.msg
        if m is None or (rec.sysid, rec.compid) != (1, 1):
            continue  # the GCS (255), the SiK radio (51), cameras: not the autopilot
        t, kind_ = rec.timestamp_s, m.get_type()
        prof.times[kind_].append(t)
        if kind_ == "GLOBAL_POSITION_INT":
            rel_alt_m = m.relative_alt / 1000
        elif kind_ == "HEARTBEAT":
            prof.types[m.type] += 1
            prof.autopilots[m.autopilot] += 1
            prof.versions[m.mavlink_version] += 1
            name_ = mode_name(kind, m.custom_mode)
            prof.mode_numbers[name_] = m.custom_mode
            phase = "ground" if rel_alt_m < 1.0 else "air" if rel_alt_m > 5.0 else "?"
            key = (name_, bool(m.base_mode & 128), phase)
            prof.base_modes.setdefault(key, Counter())[m.base_mode] += 1
            prof.statuses.setdefault(key, Counter())[m.system_status] += 1
        elif kind_ == "SYS_STATUS":
            prof.sensors_present |= m.onboard_control_sensors_present
        elif kind_ == "AUTOPILOT_VERSION":
            prof.capabilities = m.capabilities
        elif kind_ == "GPS_RAW_INT" and m.fix_type >= 3:
            prof.eph_cm.append(m.eph)
        elif kind_ == "STATUSTEXT":
            prof.texts.append(m.text)
    return prof


def gcs_stream_requests(path: Path) -> dict[int, int]:
    """REQUEST_DATA_STREAM stream id -> rate that the log's ground station asked for."""
    asked: dict[int, int] = {}
    for rec in TlogReader(path, decode={"REQUEST_DATA_STREAM"}).messages({"REQUEST_DATA_STREAM"}):
        if rec.sysid != 1 and rec.msg.start_stop:
            asked[rec.msg.req_stream_id] = rec.msg.req_message_rate
    return asked


class GroundStation:
    """A pymavlink ground station (255/190) on a raw socket, recording a tlog as it goes."""

    def __init__(self, tlog: Path) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.01)
        self.port = self.sock.getsockname()[1]
        self.tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.tlog = TlogWriter(tlog)
        self.peer: tuple[str, int] | None = None
        self.t0 = time.monotonic()
        self.next_beat = 0.0
        self.last: dict[str, object] = {}
        self.mission: list[object] = []
        # the log's pilot held the throttle stick: MANUAL_CONTROL z beside each heartbeat
        # (ArduCopter takes it as an RC override), None: no pilot, the stick at its bottom
        self.throttle: int | None = None
        self.next_stick = 0.0

    def now(self) -> float:  # simulated seconds since we started
        return (time.monotonic() - self.t0) * SPEEDUP

    def stamp(self) -> int:
        return EPOCH_US + round(self.now() * 1e6)

    def send(self, msg: object) -> None:
        assert self.peer is not None
        raw = msg.pack(self.tx)
        self.tlog.write(raw, self.stamp())
        self.sock.sendto(raw, self.peer)

    def pump(self) -> None:
        try:
            data, self.peer = self.sock.recvfrom(65536)
        except TimeoutError:
            pass
        else:
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.tlog.write(m.get_msgbuf(), self.stamp())
                self.last[m.get_type()] = m
                if m.get_type() == "MISSION_REQUEST_INT":
                    self.send(self.mission[m.seq])
        if self.peer is not None and self.now() >= self.next_beat:
            self.next_beat = self.now() + 1.0
            self.send(self.tx.heartbeat_encode(6, 8, 0, 0, 4))
        if self.peer is not None and self.throttle is not None and self.now() >= self.next_stick:
            # 4 Hz of simulated time: well inside RC_OVERRIDE_TIME even when this
            # wall-clock-paced loop is late
            self.next_stick = self.now() + 0.25
            self.send(self.tx.manual_control_encode(1, 0, 0, self.throttle, 0, 0))

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> float:
        end = self.now() + seconds
        while self.now() < end:
            self.pump()
            if until is not None and until():
                return self.now()
        assert until is None, f"condition not met within {seconds} simulated s"
        return self.now()

    def download(self, count: int) -> None:
        self.send(self.tx.mission_request_list_encode(1, 1, 0))
        self.run(10, lambda: "MISSION_COUNT" in self.last)
        assert self.last["MISSION_COUNT"].count == count
        for seq in range(count):
            self.send(self.tx.mission_request_int_encode(1, 1, seq, 0))
            self.run(10, lambda seq=seq: getattr(self.last.get("MISSION_ITEM_INT"), "seq", -1)
                     == seq)  # fmt: skip
        self.send(self.tx.mission_ack_encode(1, 1, 0, 0))

    def command(self, command: int, *params: float) -> None:
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(self.tx.command_long_encode(1, 1, command, 0, *p))

    def mode(self, name: str) -> None:
        self.send(self.tx.set_mode_encode(1, 1, ARDUPILOT.modes[_MODE[name]]))
        self.run(10, lambda: self.custom_mode() == ARDUPILOT.modes[_MODE[name]])

    def custom_mode(self) -> int | None:
        hb = self.last.get("HEARTBEAT")
        return None if hb is None else hb.custom_mode

    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & 128)

    def rel_alt_m(self) -> float:
        gpi = self.last.get("GLOBAL_POSITION_INT")
        return 0.0 if gpi is None else gpi.relative_alt / 1000


_MODE = {ARDUPILOT.mode_names[m]: m for m in ARDUPILOT.modes}


def fly_our_vehicle(tmp: Path, mp_requests: dict[int, int]) -> tuple[Profile, dict[str, tuple]]:
    """Fly a live ArduPilot-flavour vehicle through the logs' modes; returns its profile
    and the simulated-time windows of the two stream-rate phases."""
    gcs = GroundStation(tmp / "ours.tlog")
    cmd = [sys.executable, "-m", "vehicle_sim", "--count", "1", "--flavor", "ardupilot",
           "--speedup", f"{SPEEDUP:g}", "--base-port", str(gcs.port),
           "--home", "49.2573,-123.2431,88", "--gps-noise", "1.5", "--seed", "1",
           "--no-status"]  # fmt: skip
    fleet = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        gcs.run(60, lambda: gcs.peer is not None and "HEARTBEAT" in gcs.last)
        for stream, rate in sorted(mp_requests.items()):  # what Mission Planner asked for
            gcs.send(gcs.tx.request_data_stream_encode(1, 1, stream, rate, 1))
        gcs.send(gcs.tx.param_request_list_encode(1, 1))
        gcs.send(gcs.tx.autopilot_version_request_encode(1, 1))
        mp_start = gcs.run(12)  # STABILIZE, disarmed, on the ground
        gcs.mode("LOITER")
        gcs.run(12)
        home = gcs.last["HOME_POSITION"]
        lat, lon = home.latitude, home.longitude
        items = [(16, 0, lat, lon, 0.0), (22, 3, lat, lon, 10.0),
                 (16, 3, lat + 3000, lon, 10.0), (16, 3, lat + 3000, lon + 4500, 10.0)]  # fmt: skip
        gcs.mission = [gcs.tx.mission_item_int_encode(1, 1, seq, frame, c, 0, 1, 0, 0, 0, 0,
                                                      x, y, z, 0)
                       for seq, (c, frame, x, y, z) in enumerate(items)]  # fmt: skip
        gcs.send(gcs.tx.mission_count_encode(1, 1, len(items), 0))
        gcs.run(10, lambda: "MISSION_ACK" in gcs.last)
        gcs.download(len(items))  # as Mission Planner reads a mission back
        gcs.mode("AUTO")
        gcs.run(10)  # AUTO, disarmed
        gcs.mode("GUIDED")
        gcs.command(400, 1)
        gcs.run(10, gcs.armed)
        gcs.run(8)  # GUIDED, armed, on the ground
        gcs.command(22, 0, 0, 0, 0, 0, 0, 20)
        gcs.run(30, lambda: gcs.rel_alt_m() > 19)
        gcs.run(8)  # GUIDED, armed, in the air
        gcs.throttle = 500  # centred: LOITER holds its altitude
        gcs.mode("LOITER")
        gcs.run(10)
        gcs.throttle = None
        gcs.mode("AUTO")
        mp_end = gcs.run(12)
        gcs.send(gcs.tx.request_data_stream_encode(1, 1, 0, 4, 1))  # MAVProxy: all at 4 Hz
        all4_start = gcs.run(2)
        all4_end = gcs.run(25)  # AUTO flies its waypoints
        gcs.mode("RTL")
        gcs.run(90, lambda: not gcs.armed())  # home, landed, disarmed
        gcs.run(5)
        gcs.mode("STABILIZE")
        gcs.command(400, 1)
        gcs.run(10, gcs.armed)
        gcs.run(3)  # STABILIZE, armed, on the ground
        gcs.command(400, 0)
        gcs.run(10, lambda: not gcs.armed())
    finally:
        fleet.terminate()
        try:
            fleet.wait(5)
        except subprocess.TimeoutExpired:
            fleet.kill()
            fleet.wait(5)
        gcs.tlog.close()
        gcs.sock.close()
    windows = {"copter": (mp_start, mp_end), "plane": (all4_start, all4_end)}
    prof = read_profile(tmp / "ours.tlog", "copter", "ours")
    for kind in prof.times:
        prof.times[kind] = [t - EPOCH_US / 1e6 for t in prof.times[kind]]
    return prof, windows


def bit_names(enum: str, bits: int) -> set[str]:
    """Names of the set bits of a MAVLink bitmask enum (prefixes dropped)."""
    prefix = {"MAV_SYS_STATUS_SENSOR": "MAV_SYS_STATUS_"}.get(enum, enum + "_")
    return {
        entry.name.removeprefix(prefix).removeprefix("SENSOR_")
        for value, entry in mavlink.enums[enum].items()
        if value and value & (value - 1) == 0 and bits & value and entry.name.startswith(prefix)
    }


def compare(
    real: Profile, ours: Profile, ours_rates: dict[str, float], same: list[str]
) -> list[tuple[str, str, str]]:
    """(what, item, detail) for every difference between a real log and our vehicle;
    what agrees is appended to ``same`` as text."""
    out: list[tuple[str, str, str]] = []
    k = real.kind

    def diff(what: str, item: str, detail: str) -> None:
        out.append((what, item, detail))

    if set(real.types) != set(ours.types):
        diff("heartbeat.type", "type", f"real {dict(real.types)}, ours {dict(ours.types)}")
    if set(real.autopilots) != set(ours.autopilots):
        diff("heartbeat.autopilot", "autopilot", f"real {real.autopilots}, ours {ours.autopilots}")
    if set(real.versions) != set(ours.versions):
        diff("heartbeat.mavlink_version", "version", f"real {real.versions}, ours {ours.versions}")
    for key in sorted(set(real.base_modes) & set(ours.base_modes)):
        if "?" in key:
            continue
        r_base = real.base_modes[key].most_common(1)[0][0]
        o_base = ours.base_modes[key].most_common(1)[0][0]
        if r_base != o_base:
            diff("heartbeat.base_mode", str(key), f"real {r_base}, ours {o_base}")
        else:
            same.append(f"heartbeat {key}: base_mode {o_base}")
        # ArduCopter goes ACTIVE as soon as the throttle lifts the landed flag: on the ground
        # a real log shows both; ours must be one the real autopilot showed (>= 10 %)
        seen = real.statuses[key]
        usual = {st for st, n in seen.items() if n >= 0.1 * seen.total()}
        o_st = ours.statuses[key].most_common(1)[0][0]
        names = sorted(NOMINAL.get(st, str(st)) for st in usual)
        if o_st not in usual:
            diff("heartbeat.system_status", str(key), f"real {names}, "
                 f"ours {NOMINAL.get(o_st, o_st)}")  # fmt: skip
        else:
            same.append(f"heartbeat {key}: system_status {NOMINAL.get(o_st, o_st)} "
                        f"(real {names})")  # fmt: skip
    for name, number in sorted(real.mode_numbers.items()):
        if name not in ours.mode_numbers and name not in _MODE:
            diff("mode_only_real", name, f"custom_mode {number}")
        elif name in _MODE and ARDUPILOT.modes[_MODE[name]] != number:
            diff("mode_number", name, f"real {number}, ours {ARDUPILOT.modes[_MODE[name]]}")
        else:
            same.append(f"mode {name}: custom_mode {number}")
    real_set, our_set = set(real.times), set(ours.times)
    for name in sorted(real_set - our_set):
        diff("only_real", name, f"{len(real.times[name])} in the log")
    for name in sorted(our_set - real_set):
        diff("only_ours", name, f"{len(ours.times[name])} sent")
    slow, fast = RATE_RATIO[k]
    for name in sorted(real_set & our_set):
        ours_hz, real_hz = ours_rates.get(name, 0.0), real.rate_hz(name)
        if ours_hz >= 0.5 and real_hz >= 0.5:
            text = f"real {real_hz:.2f} Hz, ours {ours_hz:.2f} Hz"
            if slow <= real_hz / ours_hz <= fast:
                same.append(f"rate {name}: {text}")
            else:
                diff("rate", name, text)
    for what, a, b in (("sensor_only_real", real, ours), ("sensor_only_ours", ours, real)):
        for bit in sorted(bit_names("MAV_SYS_STATUS_SENSOR", a.sensors_present)
                          - bit_names("MAV_SYS_STATUS_SENSOR", b.sensors_present)):  # fmt: skip
            diff(what, bit, "SYS_STATUS onboard_control_sensors_present")
    if real.capabilities is not None and ours.capabilities is not None:
        theirs = bit_names("MAV_PROTOCOL_CAPABILITY", real.capabilities)
        mine = bit_names("MAV_PROTOCOL_CAPABILITY", ours.capabilities)
        for bit in sorted(theirs - mine):
            diff("capability_only_real", bit, "AUTOPILOT_VERSION capabilities")
        for bit in sorted(mine - theirs):
            diff("capability_only_ours", bit, "AUTOPILOT_VERSION capabilities")
    r_eph, o_eph = median(real.eph_cm), median(ours.eph_cm)
    if not 0.5 <= o_eph / r_eph <= 2.0:
        diff("gps.eph", "median", f"real {r_eph} cm, ours {o_eph} cm")
    else:
        same.append(f"GPS_RAW_INT eph (HDOP x 100): real median {r_eph}, ours {o_eph}")
    return out


def reason(kind: str, what: str, item: str) -> str | None:
    """Why a difference is intended, or None if it is not."""
    for key in ((f"{kind}:{what}", item), (what, item), (f"{kind}:{what}", "*")):
        if key in ALLOWED:
            return ALLOWED[key]
    return None


def test_ardupilot_flavour_matches_real_ardupilot_logs(tmp_path: Path, shared_data: Path) -> None:
    tlogs = shared_data / "tlogs"
    mp_requests = gcs_stream_requests(tlogs / "phoenix_2018-09-17_16-44-06.tlog")
    assert mp_requests == {1: 2, 2: 2, 3: 2, 6: 2, 10: 4, 11: 4, 12: 2}
    ours, windows = fly_our_vehicle(tmp_path, mp_requests)
    # the flight went through every state the comparison needs
    for key in [("STABILIZE", False, "ground"), ("LOITER", False, "ground"),
                ("AUTO", False, "ground"), ("GUIDED", True, "ground"), ("GUIDED", True, "air"),
                ("LOITER", True, "air"), ("AUTO", True, "air"), ("RTL", True, "air"),
                ("STABILIZE", True, "ground")]:  # fmt: skip
        assert key in ours.base_modes, f"our flight never showed {key}"
    assert ours.capabilities is not None, "no AUTOPILOT_VERSION for AUTOPILOT_VERSION_REQUEST"
    failures, lines, agreements = [], [], []
    for log, kind in LOGS.items():
        real = read_profile(tlogs / log, kind, log)
        rates = {name: ours.rate_hz(name, windows[kind]) for name in ours.times}
        rates["HEARTBEAT"] = ours.rate_hz("HEARTBEAT")
        same: list[str] = []
        for what, item, detail in compare(real, ours, rates, same):
            why = reason(kind, what, item)
            lines.append(f"{log}: {what} {item}: {detail} -- {why or 'NOT ALLOWED'}")
            if why is None:
                failures.append(lines[-1])
        agreements += [f"{log}: {text}" for text in same]
    # modes we have, against pymavlink's ArduCopter table, and the banner's form
    for mode, number in ARDUPILOT.modes.items():
        assert mavutil.mode_mapping_acm[number] == ARDUPILOT.mode_names[mode]
    assert any(t.startswith("ArduCopter V4.") for t in ours.texts), ours.texts
    print("agreements between our ArduPilot flavour and the real logs:")
    print("\n".join(agreements))
    print("differences between our ArduPilot flavour and the real logs:")
    print("\n".join(lines))
    assert not failures, "differences that matter:\n" + "\n".join(failures)
