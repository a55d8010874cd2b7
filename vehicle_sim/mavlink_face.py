"""The MAVLink face of one vehicle: datagrams in -> intents; state -> frames out (sans-I/O).

``receive(datagram, now_s, wall_s)`` returns the replies to send at once (every
COMMAND_LONG / COMMAND_INT gets exactly one COMMAND_ACK addressed to its sender);
``tick(now_s, wall_s)`` returns the telemetry due at simulated time ``now_s``. Stream
intervals are simulated seconds; at ``--speedup S`` a stream of R Hz goes out at
``min(R * S, stream_cap_hz)`` frames per wall second (HEARTBEAT is never capped). Frames
for another system id, unknown ids, bad checksums and malformed payloads are counted in
``stats`` and ignored; no input makes this class raise.

With a signing key (``signing_key``, or one a trusted SETUP_SIGNING sets) every frame out
is signed, and a frame in is handled only if it is signed with the key and not a replay
(the firmware's ``unsigned_allowed`` messages excepted); the rest are counted by reason
in ``signing.rejected``. Signing timestamps run on ``boot_unix_s`` + simulated time.
"""

from __future__ import annotations

import logging
import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as dialect

from skyrelay.signing import Signing
from vehicle_sim.autopilot import Autopilot
from vehicle_sim.codec import Decoder, Encoder, Frame, ParseStats, c_string, message_def, msg_id
from vehicle_sim.codec import parse_datagram as _parse
from vehicle_sim.flavour import Mode
from vehicle_sim.guidance import NAV_WAYPOINT
from vehicle_sim.intents import (
    ACCEPTED,
    DENIED,
    FAILED,
    UNSUPPORTED,
    Command,
    MissionItem,
    Setpoint,
)
from vehicle_sim.missions import ACCEPTED as MAV_MISSION_ACCEPTED
from vehicle_sim.missions import ERROR as MAV_MISSION_ERROR
from vehicle_sim.missions import MISSION_ACK, MissionProtocol, item_from_float
from vehicle_sim.params import ParamType, decode_value, encode_value
from vehicle_sim.setpoints import (
    position_target_echo,
    setpoint_from_attitude,
    setpoint_from_global,
    setpoint_from_local,
)
from vehicle_sim.streams import STREAM_NAMES, STREAMS, data_stream_ids, streams_for
from vehicle_sim.telemetry import Telemetry

log = logging.getLogger(__name__)
_MSG_NAMES = {mid: cls.msgname for mid, cls in dialect.mavlink_map.items()}

COMMAND_ACK = message_def("COMMAND_ACK")
PARAM_VALUE = message_def("PARAM_VALUE")
MESSAGE_INTERVAL = message_def("MESSAGE_INTERVAL")
FTP = message_def("FILE_TRANSFER_PROTOCOL", "<BBB251s")
TIMESYNC = message_def("TIMESYNC")
PING = message_def("PING")
_PARAM_TAIL = struct.Struct("<HH16sB")
_FTP_HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst, pad, off

INBOUND = [
    "HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET",
    "REQUEST_DATA_STREAM", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
    "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_CLEAR_ALL",
    "MISSION_SET_CURRENT", "FILE_TRANSFER_PROTOCOL", "TIMESYNC", "AUTOPILOT_VERSION_REQUEST",
    "SETUP_SIGNING", "PING", "MANUAL_CONTROL", "SET_ATTITUDE_TARGET",
]  # fmt: skip
_DECODER = Decoder(
    INBOUND,
    {
        "PARAM_SET": ("<4sBB16sB", ("raw", "target_system", "target_component", "param_id",
                                    "param_type")),
        "SET_ATTITUDE_TARGET": ("<I4fffffBBB", ("time_boot_ms", "q_w", "q_x", "q_y", "q_z",
                                                "body_roll_rate", "body_pitch_rate",
                                                "body_yaw_rate", "thrust", "target_system",
                                                "target_component", "type_mask")),
        "FILE_TRANSFER_PROTOCOL": ("<BBB251s", ("target_network", "target_system",
                                                "target_component", "payload")),
        "SETUP_SIGNING": ("<QBB32s", ("initial_timestamp", "target_system", "target_component",
                                      "secret_key")),
    },
)  # fmt: skip
# Accepted and deliberately not acted on: other systems' telemetry and acks, RC input
# (the simulated vehicles have no RC receiver) and time traffic.
__all__ = ["STREAMS", "STREAM_NAMES", "FaceStats", "MavlinkFace"]
IGNORED_IDS = frozenset(
    msg_id(name)
    for name in (
        "SYSTEM_TIME", "PARAM_VALUE", "GLOBAL_POSITION_INT", "GPS_RAW_INT",
        "ATTITUDE", "SYS_STATUS", "MISSION_ACK", "RC_CHANNELS",
        "RC_CHANNELS_OVERRIDE", "COMMAND_ACK", "STATUSTEXT", "AUTOPILOT_VERSION",
        "EXTENDED_SYS_STATE",
    )
)  # fmt: skip

# MAV_PROTOCOL_CAPABILITY: MISSION_FLOAT, PARAM_FLOAT, MISSION_INT, COMMAND_INT,
# SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, FLIGHT_TERMINATION, MAVLINK2, MISSION_RALLY
_CAPABILITIES = 1 | 2 | 4 | 8 | 128 | 256 | 2048 | 8192 | 32768
_CAP_FENCE = 16384
_CAP_BYTEWISE, _CAP_C_CAST = 16, 131072
_INT32_MAX = 2**31 - 1


@dataclass(slots=True)
class FaceStats(ParseStats):
    other_target: int = 0
    ignored: int = 0  # listed in IGNORED_IDS, or a request we have no answer for
    unhandled: int = 0  # a valid message this vehicle does not implement
    rejected_setpoints: int = 0
    handler_errors: int = 0


class MavlinkFace:
    """One vehicle's MAVLink endpoint logic (owned by the server, one per vehicle)."""

    def __init__(
        self,
        ap: Autopilot,
        *,
        speedup: float = 1.0,
        stream_cap_hz: float = 0.0,
        rates_hz: dict[int, float] | None = None,
        boot_unix_s: float | None = None,
        signing_key: bytes | None = None,
        unix_clock: Callable[[], float] | None = None,
    ) -> None:
        self.ap = ap
        self.enc = Encoder(ap.sysid, 1)
        self.tel = Telemetry(ap, self.enc, boot_unix_s=boot_unix_s)
        self._boot_unix_s = 0.0 if boot_unix_s is None else boot_unix_s
        # the signing clock: the owner's UNIX time (the wall clock, or the lockstep world's),
        # read once per tick() / receive(); without one, boot time + simulated time
        self._unix_clock = unix_clock
        self._unsigned_ok = frozenset(msg_id(name) for name in ap.flavour.unsigned_allowed)
        self.signing: Signing | None = None
        self.believed = 0  # frames of the last datagram that proved the key (or all, without)
        self.refused_by_msg: Counter[int] = Counter()  # message id -> frames refused
        if signing_key is not None:
            self._use_key(signing_key)
        self.stats = FaceStats()
        self.min_interval_s = speedup / stream_cap_hz if stream_cap_hz > 0 else 0.0
        self.streams = streams_for(ap.flavour)
        self.defaults = {mid: rate for mid, (_, rate) in self.streams.items()}
        self.defaults.update(
            (mid, hz) for mid, hz in (rates_hz or {}).items() if mid in self.streams
        )
        self.interval_s: dict[int, float] = {}
        self.next_due_s: dict[int, float] = {}
        for mid, rate in self.defaults.items():
            self._set_rate(mid, rate, 0.0)
        self._builders: dict[int, Callable[[float], bytes | None]] = {
            mid: getattr(self, name) if name.startswith("position_target") else getattr(
                self.tel, name)
            for mid, (name, _) in self.streams.items()
        }  # fmt: skip
        self._next_heartbeat_s = 0.0
        self._next_any_s = 0.0
        self.target_mask = 0
        self.target_frame = 1
        self.target_local = True
        fl = ap.flavour
        types = frozenset({0, 2} if ap.faults.no_fence else {0, 1, 2})
        self.missions = MissionProtocol(
            self.enc,
            types=types,
            home_item=self._home_item if fl.mission_home_item else None,
            on_mission=ap.set_mission,
        )
        self.capabilities = _CAPABILITIES | (_CAP_BYTEWISE if fl.param_bytewise else _CAP_C_CAST)
        if not ap.faults.no_fence:
            self.capabilities |= _CAP_FENCE
        handlers: dict[str, Callable[[Frame, object, float, float], list[bytes]]] = {
            "HEARTBEAT": self._heartbeat, "COMMAND_LONG": self._command_long,
            "COMMAND_INT": self._command_int, "SET_MODE": self._set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._setpoint_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._setpoint_global,
            "PARAM_REQUEST_LIST": self._param_list, "PARAM_REQUEST_READ": self._param_read,
            "PARAM_SET": self._param_set, "REQUEST_DATA_STREAM": self._data_stream,
            "MISSION_COUNT": self._mission_count, "MISSION_ITEM_INT": self._mission_item_int,
            "MISSION_ITEM": self._mission_item,
            "MISSION_REQUEST_LIST": self._mission_request_list,
            "MISSION_REQUEST_INT": self._mission_request_int,
            "MISSION_REQUEST": self._mission_request, "MISSION_CLEAR_ALL": self._mission_clear,
            "MISSION_SET_CURRENT": self._mission_set_current,
            "FILE_TRANSFER_PROTOCOL": self._ftp, "TIMESYNC": self._timesync,
            "SETUP_SIGNING": self._setup_signing, "PING": self._ping,
            "MANUAL_CONTROL": self._manual_control,
            "SET_ATTITUDE_TARGET": self._attitude_target,
        }  # fmt: skip
        if fl.answers_version_request:
            handlers["AUTOPILOT_VERSION_REQUEST"] = self._autopilot_version_request
        self._handlers = {msg_id(name): handler for name, handler in handlers.items()}

    # -- streams ------------------------------------------------------------------------

    def _set_rate(self, msgid: int, rate_hz: float, now_s: float) -> None:
        if rate_hz > 0 and math.isfinite(rate_hz):
            self.interval_s[msgid] = max(1.0 / rate_hz, self.min_interval_s)
            self.next_due_s[msgid] = now_s
        else:
            self.interval_s.pop(msgid, None)
            self.next_due_s.pop(msgid, None)
        self._next_any_s = now_s

    def tick(self, now_s: float, wall_s: float, unix_s: float | None = None) -> list[bytes]:
        """Frames due at simulated time ``now_s`` (heartbeat, texts, streams, retries);
        ``unix_s``, when given, is the signing clock's time and overrides this face's own
        clock: the fleet reads it once for all its vehicles' step (read per vehicle, the
        clock cost more than a signature)."""
        if self.signing is not None:
            self.signing.at(self._unix_s(now_s) if unix_s is None else unix_s)
        ap = self.ap
        out: list[bytes] = []
        if ap.changed or now_s >= self._next_heartbeat_s:
            ap.changed = False
            out.append(self.tel.heartbeat(now_s))
            self._next_heartbeat_s = now_s + 1.0
        if ap.outbox:
            out.extend(self.tel.statustext(sev, text) for sev, text in ap.outbox)
            ap.outbox.clear()
        if ap.events:
            self._events(now_s, out)
        if now_s >= self._next_any_s:
            nxt = math.inf
            due = self.next_due_s
            for mid, at in due.items():
                if now_s >= at:
                    frame = self._builders[mid](now_s)
                    if frame is not None:
                        out.append(frame)
                    iv = self.interval_s[mid]
                    nxt_at = at + iv if at + iv > now_s else now_s + iv
                    due[mid] = nxt_at
                    nxt = min(nxt, nxt_at)
                else:
                    nxt = min(nxt, at)
            self._next_any_s = nxt
        if self.missions.upload is not None:
            self.missions.tick(wall_s)
            self._drain_missions(out)
        return out

    def _drain_missions(self, out: list[bytes]) -> None:
        """The mission protocol's frames, where they belong in ``out``: frames leave in the
        order they were numbered, as a real autopilot's do."""
        if self.missions.out:
            out.extend(self.missions.out)
            self.missions.out.clear()

    def _events(self, now_s: float, out: list[bytes]) -> None:
        for kind, value in self.ap.events:
            if kind == "reached":
                self.missions.reached(value)
                self._drain_missions(out)
            elif kind == "mission_current":
                out.append(self.tel.mission_current(now_s))
            elif kind == "home":  # home set: HOME_POSITION and the EKF origin, as ArduPilot
                for frame in (self.tel.home_position(now_s), self.tel.gps_global_origin(now_s)):
                    if frame is not None:
                        out.append(frame)
        self.ap.events.clear()

    def position_target_local_ned(self, now_s: float) -> bytes | None:
        return position_target_echo(self, now_s, local=True)

    def position_target_global_int(self, now_s: float) -> bytes | None:
        return position_target_echo(self, now_s, local=False)

    # -- inbound ------------------------------------------------------------------------

    def receive(self, data: bytes, now_s: float, wall_s: float) -> list[bytes]:
        """Handle one datagram; returns the frames to send back at once."""
        if self.signing is not None:
            self.signing.at(self._unix_s(now_s))
        out: list[bytes] = []
        stats = self.stats
        self.believed = 0
        for frame in _parse(data, stats):
            signing = self.signing
            if signing is not None:
                if signing.check(frame.signed, frame.sysid, frame.compid, frame.msgid):
                    self.refused_by_msg[frame.msgid] += 1
                    continue
                if frame.signed:  # proof of the key (an allowed unsigned frame is none)
                    self.believed += 1
            else:
                self.believed += 1
            handler = self._handlers.get(frame.msgid)
            if handler is None:
                if frame.msgid in IGNORED_IDS:
                    stats.ignored += 1
                else:
                    stats.unhandled += 1
                continue
            try:
                msg = _DECODER.decode(frame.msgid, frame.payload)
                target = getattr(msg, "target_system", 0)
                if target not in (0, self.ap.sysid):
                    stats.other_target += 1
                    continue
                out.extend(handler(frame, msg, now_s, wall_s))
            except Exception:  # a malformed field must never take the vehicle down
                stats.handler_errors += 1
                log.debug("vehicle %d: error handling msg %d", self.ap.sysid, frame.msgid,
                          exc_info=True)  # fmt: skip
            self._drain_missions(out)
        return out

    # -- signing ------------------------------------------------------------------------

    def _unix_s(self, now_s: float) -> float:
        clock = self._unix_clock
        return self._boot_unix_s + now_s if clock is None else clock()

    def _use_key(self, key: bytes, initial_timestamp: int = 0, now_s: float = 0.0) -> None:
        # no clock: tick() and receive() tell it the time, once per call (not per frame)
        signing = Signing(key, allow_unsigned=self._unsigned_ok)
        signing.newest = initial_timestamp
        signing.at(self._unix_s(now_s))
        self.signing = self.enc.signing = signing

    def _setup_signing(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        # A vehicle started without a key ignores it, as before signing existed; with one,
        # only a frame believed gets here (signed with the current key: a trusted link).
        # The new key holds for the run; all zeros with timestamp 0 switch signing off, as
        # ArduPilot's load_signing_key and PX4's MavlinkSignControl do.
        if self.signing is None:
            self.stats.unhandled += 1
            return []
        key = bytes(msg.secret_key)
        if not any(key) and msg.initial_timestamp == 0:
            self.signing = self.enc.signing = None
        else:
            self._use_key(key, max(msg.initial_timestamp, self.signing.newest), now_s)
        log.info("vehicle %d: signing %s by SETUP_SIGNING from %d/%d", self.ap.sysid,
                 "on" if self.signing else "off", frame.sysid, frame.compid)  # fmt: skip
        return []

    def signing_status(self) -> dict[str, Any]:
        """Frames believed and refused by reason (the control port's ``signing``)."""
        if self.signing is None:
            return {"enabled": False}
        by_msg = {
            _MSG_NAMES.get(mid, str(mid)): n for mid, n in sorted(self.refused_by_msg.items())
        }
        return {"enabled": True, **self.signing.counts(), "refused_by_message": by_msg}

    def _ack(self, frame: Frame, command: int, result: int, seq: int | None = None) -> bytes:
        return self.enc.pack(COMMAND_ACK, command, result, 0, 0, frame.sysid, frame.compid,
                             seq=seq)  # fmt: skip

    def _heartbeat(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if frame.sysid != self.ap.sysid:
            self.ap.gcs_heartbeat(frame.sysid, msg.type, now_s)
        return []

    def _command_long(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if msg.target_component not in (0, 1):
            self.stats.other_target += 1
            return []  # for a camera or gimbal of ours that does not exist: not our answer
        cmd = Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                      msg.param5, msg.param6, msg.param7)  # fmt: skip
        return self._command(frame, cmd, now_s)

    def _command_int(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if msg.target_component not in (0, 1):
            self.stats.other_target += 1
            return []
        scale = 1e-7 if msg.frame in (0, 3, 5, 6, 10, 11) else 1e-4
        x = math.nan if msg.x == _INT32_MAX else msg.x * scale
        y = math.nan if msg.y == _INT32_MAX else msg.y * scale
        cmd = Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4, x, y,
                      msg.z, msg.frame)  # fmt: skip
        return self._command(frame, cmd, now_s)

    def _command(self, frame: Frame, cmd: Command, now_s: float) -> list[bytes]:
        # The ACK goes out first, so it takes the first sequence number, though its result
        # is known only once the answer (AUTOPILOT_VERSION, ...) has been built.
        ack_seq = self.enc.reserve()
        extra: list[bytes] = []
        c = cmd.command
        if c == 511:  # SET_MESSAGE_INTERVAL
            result = self._message_interval(cmd, now_s)
        elif c == 510:  # GET_MESSAGE_INTERVAL
            mid = -1 if math.isnan(cmd.p1) else int(cmd.p1)
            iv = self.interval_s.get(mid)
            us = -1 if iv is None else round(iv * 1e6)
            extra.append(self.enc.pack(MESSAGE_INTERVAL, us, mid & 0xFFFF))
            result = ACCEPTED
        elif c == 512:  # REQUEST_MESSAGE
            result = self._request_message(cmd.p1, now_s, extra)
        elif c == 520:  # REQUEST_AUTOPILOT_CAPABILITIES
            result = self._request_message(148.0, now_s, extra)
        elif c == 410:  # GET_HOME_POSITION
            result = self._request_message(242.0, now_s, extra)
        elif c in (246, 519):  # reboot, PROTOCOL_VERSION: not simulated
            result = UNSUPPORTED
        else:
            result = self.ap.command(cmd, now_s)
        frames = [self._ack(frame, c, result, ack_seq), *extra]
        # texts the command produced go out right after its ACK
        frames.extend(self.tel.statustext(s, t) for s, t in self.ap.outbox)
        self.ap.outbox.clear()
        return frames

    def _message_interval(self, cmd: Command, now_s: float) -> int:
        if self.ap.faults.no_message_interval:
            return UNSUPPORTED
        if math.isnan(cmd.p1) or math.isnan(cmd.p2):
            return DENIED
        mid = int(cmd.p1)
        if mid not in self.streams:
            return DENIED if mid != 0 else ACCEPTED  # HEARTBEAT keeps its 1 Hz
        if cmd.p2 == -1:
            self._set_rate(mid, 0.0, now_s)
        elif cmd.p2 == 0:
            self._set_rate(mid, self.defaults.get(mid, 0.0), now_s)
        elif cmd.p2 > 0:
            self._set_rate(mid, 1e6 / cmd.p2, now_s)
        else:
            return DENIED
        return ACCEPTED

    def _request_message(self, p1: float, now_s: float, extra: list[bytes]) -> int:
        if math.isnan(p1):
            return DENIED
        mid = int(p1)
        if mid == 148:
            extra.append(self.tel.autopilot_version(now_s, self.capabilities))
            return ACCEPTED
        if mid == 0:
            extra.append(self.tel.heartbeat(now_s))
            return ACCEPTED
        if mid == 49:  # GPS_GLOBAL_ORIGIN: on request, not streamed
            origin = self.tel.gps_global_origin(now_s)
            if origin is None:
                return FAILED
            extra.append(origin)
            return ACCEPTED
        builder = self._builders.get(mid)
        if builder is None:
            return UNSUPPORTED
        frame = builder(now_s)
        if frame is None:
            return FAILED  # e.g. HOME_POSITION before a GPS fix
        extra.append(frame)
        return ACCEPTED

    def _set_mode(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        result = self.ap.set_custom_mode(msg.base_mode, msg.custom_mode, now_s)
        frames = [self._ack(frame, self.ap.flavour.set_mode_ack_command, result)]
        frames.extend(self.tel.statustext(s, t) for s, t in self.ap.outbox)
        self.ap.outbox.clear()
        return frames

    def _setpoint_local(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        sp = setpoint_from_local(self.ap, msg)
        return self._setpoint(sp, msg, now_s, local=True)

    def _setpoint_global(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        sp = setpoint_from_global(self.ap, msg)
        return self._setpoint(sp, msg, now_s, local=False)

    def _attitude_target(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if not self.ap.flavour.attitude_targets:
            self.stats.unhandled += 1
            return []
        self._take(setpoint_from_attitude(self.ap, msg), now_s)
        return []

    def _setpoint(self, sp: Setpoint | None, msg, now_s: float, *, local: bool) -> list[bytes]:
        if self._take(sp, now_s):  # the POSITION_TARGET_* echo says what it took
            self.target_mask, self.target_frame, self.target_local = (
                msg.type_mask, msg.coordinate_frame, local,
            )  # fmt: skip
        return []

    def _take(self, sp: Setpoint | None, now_s: float) -> bool:
        """Hand ``sp`` to the autopilot; a setpoint it cannot read or refuses is counted."""
        if sp is None or not self.ap.position_target(sp, now_s):
            self.stats.rejected_setpoints += 1
            return False
        return True

    # -- parameters ---------------------------------------------------------------------

    def _param_value(self, index: int) -> bytes:
        params = self.ap.params
        d, value = params.at(index)
        raw = encode_value(value, d.type, bytewise=self.ap.flavour.param_bytewise)
        tail = _PARAM_TAIL.pack(len(params), index, d.name.encode("ascii"), int(d.type))
        return self.enc.frame(PARAM_VALUE, raw + tail)

    def _param_list(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        banner = (
            [self.tel.statustext(6, t) for t in self.tel.banner()]
            if self.ap.flavour.banner_on_param_list
            else []
        )
        return banner + [self._param_value(i) for i in range(len(self.ap.params))]

    def _param_read(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        params = self.ap.params
        if msg.param_index == -1:
            index = params.index_of(c_string(msg.param_id))
        else:
            index = msg.param_index if 0 <= msg.param_index < len(params) else None
        if index is None:
            self.stats.ignored += 1
            return []  # unknown names get no answer (as PX4 and ArduPilot do)
        return [self._param_value(index)]

    def _param_set(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        params = self.ap.params
        index = params.index_of(c_string(msg.param_id))
        if index is None:
            self.stats.ignored += 1
            return []
        d, _ = params.at(index)
        bytewise = self.ap.flavour.param_bytewise and msg.param_type != ParamType.REAL32
        value = decode_value(msg.raw, d.type if bytewise else ParamType.REAL32, bytewise=bytewise)
        if not math.isfinite(value):
            self.stats.ignored += 1
            return [self._param_value(index)]  # refused: report the value kept
        params.set(d.name, value)
        return [self._param_value(index)]

    def _data_stream(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        ids = data_stream_ids(msg.req_stream_id, self.streams)
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for mid in ids:
            self._set_rate(mid, rate, now_s)
        return []

    # -- missions -----------------------------------------------------------------------

    def _home_item(self) -> MissionItem:
        ap = self.ap
        hx, hy, hz = ap.home or ap.origin
        lat, lon, alt = ap.frame.to_geodetic(hx, hy, hz)
        return MissionItem(0, 0, 16, 0, 1, x=round(lat * 1e7), y=round(lon * 1e7), z=alt)

    def _mission_count(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        self.missions.count((frame.sysid, frame.compid), msg.count, msg.mission_type, wall_s)
        return []

    def _mission_item_int(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        item = MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                           msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z,
                           msg.mission_type)  # fmt: skip
        return self._mission_item_in(frame, item, wall_s)

    def _mission_item(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        return self._mission_item_in(frame, item_from_float(msg), wall_s)

    def _mission_item_in(self, frame: Frame, item: MissionItem, wall_s: float) -> list[bytes]:
        if item.current == 2 and item.mission_type == 0 and self.ap.flavour.guided_goto_items:
            return [self._guided_goto(frame, item)]
        self.missions.item((frame.sysid, frame.compid), item, wall_s)
        return []

    def _guided_goto(self, frame: Frame, item: MissionItem) -> bytes:
        """ArduPilot's "guided mode waypoint" (MAVProxy's ``guided LAT LON ALT``, Mission
        Planner's "fly to here"): GCS_MAVLINK::handle_mission_item with current == 2 hands
        it to handle_guided_request, which takes it only in GUIDED; answered MISSION_ACK."""
        ap = self.ap
        target = None
        if ap.mode is Mode.GUIDED and item.command == NAV_WAYPOINT:
            target = ap.global_to_world(item.x * 1e-7, item.y * 1e-7, item.z, item.frame)
        if target is not None:
            ap.guided = Setpoint(*target)
        result = MAV_MISSION_ACCEPTED if target is not None else MAV_MISSION_ERROR
        return self.enc.pack(MISSION_ACK, frame.sysid, frame.compid, result, 0)

    def _mission_request_list(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        self.missions.request_list((frame.sysid, frame.compid), msg.mission_type)
        return []

    def _mission_request_int(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        self.missions.request((frame.sysid, frame.compid), msg.seq, msg.mission_type, as_int=True)
        return []

    def _mission_request(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        self.missions.request((frame.sysid, frame.compid), msg.seq, msg.mission_type, as_int=False)
        return []

    def _mission_clear(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        self.missions.clear((frame.sysid, frame.compid), msg.mission_type)
        return []

    def _mission_set_current(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if 0 <= msg.seq < max(1, len(self.ap.mission)):
            self.ap.jump_to(msg.seq, now_s)
        return []

    # -- odds and ends ------------------------------------------------------------------

    def _ftp(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        """MAVLink FTP is not implemented: NAK every request, so clients fall back at once."""
        seq, session, opcode, _, _, _, _, offset = _FTP_HEADER.unpack_from(msg.payload)
        if opcode in (1, 2):  # TerminateSession, ResetSessions: nothing to end, ACK
            reply_op, size, data = 128, 0, b""
        else:
            # FileNotFound for opens and directory lists, UnknownCommand for the rest
            error = 10 if opcode in (3, 4, 6, 7) else 7
            reply_op, size, data = 129, 1, bytes((error,))
        header = _FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply_op, size, opcode, 0, 0,
                                  offset)  # fmt: skip
        return [self.enc.pack(FTP, 0, frame.sysid, frame.compid, header + data)]

    def _autopilot_version_request(
        self, frame: Frame, msg, now_s: float, wall_s: float
    ) -> list[bytes]:
        return [self.tel.autopilot_version(now_s, self.capabilities)]

    def _ping(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        # a request has target 0/0; the answer echoes it, addressed to the asker (PX4
        # MavlinkReceiver::handle_message_ping, ArduPilot GCS_MAVLINK::handle_ping)
        if msg.target_system != 0 or msg.target_component != 0:
            return []  # an answer to someone's ping, or a ping meant for another system
        return [self.enc.pack(PING, msg.time_usec, msg.seq, frame.sysid, frame.compid)]

    def _manual_control(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if msg.target not in (0, self.ap.sysid):
            self.stats.other_target += 1
            return []
        # z is the throttle axis, 0..1000 in both firmwares (ArduPilot's
        # handle_manual_control_axes, PX4's MavlinkReceiver); an unused axis is INT16_MAX.
        # Whether a broadcast (target 0) counts is the firmware's rule.
        if msg.z != 32767:
            self.ap.manual_control(frame.sysid, msg.z / 1000, now_s, target=msg.target)
        return []

    def _timesync(self, frame: Frame, msg, now_s: float, wall_s: float) -> list[bytes]:
        if msg.tc1 != 0:
            return []
        return [self.enc.pack(TIMESYNC, round(now_s * 1e9), msg.ts1)]
