"""A scripted MAVLink peer over real loopback UDP, for unit tests of the links' logic.

(A module of its own, not conftest.py: several test folders have a conftest, and
``from conftest import ...`` would pick whichever was imported last.)

It is a fake on purpose (tests of acks, retries, routing and loss handling need a peer
that misbehaves on cue); the contract tests fly the real vehicle_sim instead. One
``ScriptedPeer`` is one UDP socket carrying one or more system ids, like a PX4 SITL
instance (sends to the GCS port first) or a radio / MAVProxy multiplexer. It can drop,
delay, duplicate and reorder packets in both directions from a seeded generator.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import socket
import struct
from collections import Counter
from collections.abc import Callable, Coroutine
from contextlib import AbstractAsyncContextManager
from dataclasses import dataclass, field
from typing import Any, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ground_station.links import wire
from ground_station.links.codec import raw_payload
from skyrelay.lockstep import run_on_virtual_time

T = TypeVar("T")
# the ``connected`` fixture: (config, sysids, connection=..., **peer kwargs) -> (conn, peer)
Connect = Callable[..., AbstractAsyncContextManager[tuple[Any, "ScriptedPeer"]]]
CommandHandler = Callable[["Vehicle", Any], None]

PX4, ARDUPILOT = 12, 3
HOME = (47.397742, 8.545594, 488.0)
ACCEPTED = 0


def free_udp_block(count: int) -> int:
    """A port p with p .. p + count - 1 free for UDP, below the ephemeral range."""
    rnd = random.Random()
    for _ in range(1000):
        port = rnd.randrange(20000, 32000 - count)
        free = True
        for p in range(port, port + count):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                try:
                    sock.bind(("127.0.0.1", p))
                except OSError:
                    free = False
                    break
        if free:
            return port
    raise RuntimeError("no free UDP port block")


def run(coro: Coroutine[Any, Any, T], timeout_s: float = 30.0) -> T:
    """Run one async test body with a hard deadline (no test may hang)."""

    async def bounded() -> T:
        async with asyncio.timeout(timeout_s):
            return await coro

    return asyncio.run(bounded())


def run_virtual(coro: Coroutine[Any, Any, T], timeout_s: float = 30.0) -> T:
    """:func:`run` on virtual time: the connection and the peer share this loop, so every
    timeout, retry and heartbeat follows one clock that jumps over idle waits; a loaded
    machine cannot make a reply come "late" (tests with a peer in this process only)."""

    async def bounded() -> T:
        async with asyncio.timeout(timeout_s):
            return await coro

    return run_on_virtual_time(bounded())


async def eventually(cond: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Wait for a condition on peer-side state (plain attributes, no event to await)."""
    async with asyncio.timeout(timeout_s):
        while not cond():  # noqa: ASYNC110 (the peer's counters have no event; polled with a deadline)
            await asyncio.sleep(0.01)


@dataclass
class Impairment:
    """Per direction: loss probability, extra delay, jitter (reorders), duplicates."""

    loss: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    # message type -> how many of the next ones to drop, whatever the probabilities say
    drop_next: Counter[str] = field(default_factory=Counter)


@dataclass
class Vehicle:
    sysid: int
    autopilot: int
    mav: mavlink.MAVLink
    vehicle_type: int = 2  # quadrotor
    armed: bool = False
    custom_mode: int = 0
    landed_state: int = 1  # on ground
    lat_deg: float = HOME[0]
    lon_deg: float = HOME[1]
    alt_rel_m: float = 0.0
    silent: bool = False  # neither sends nor answers
    frozen: bool = False  # answers, but sends no telemetry
    # MAV_CMD -> results to answer with, first first; when empty: ACCEPTED and the effect.
    ack_script: dict[int, list[int]] = field(default_factory=dict)
    params: dict[str, tuple[bytes, int]] = field(default_factory=dict)
    read_only: set[str] = field(default_factory=set)
    missions: dict[int, list[Any]] = field(default_factory=dict)
    mission_result: dict[int, int] = field(default_factory=dict)  # mission_type -> MAV_MISSION_*
    cancel_on_busy_count: bool = False  # a COUNT mid-transfer: ACK OPERATION_CANCELLED (PX4)
    error_on_stray_item: bool = False  # an item outside any transfer: ACK ERROR
    gives_up: int = 0  # so many uploads cancelled at once (its item timeout after lost items)
    commands: list[tuple[int, int]] = field(default_factory=list)  # (command, confirmation)
    setpoints: list[Any] = field(default_factory=list)
    events: list[str] = field(default_factory=list)  # "cmd 176", "sp", in arrival order
    received: Counter[str] = field(default_factory=Counter)
    _upload: dict[int, tuple[int, list[Any]]] = field(default_factory=dict)

    def param(self, name: str, value: float | int, param_type: int) -> None:
        """Store as the autopilot would: PX4 ints bytewise, ArduPilot ints as float."""
        if param_type == 9:
            raw = struct.pack("<f", value)
        elif self.autopilot == PX4:
            raw = struct.pack("<i", int(value))
        else:
            raw = struct.pack("<f", float(value))
        self.params[name] = (raw, param_type)


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, peer: ScriptedPeer) -> None:
        self.peer = peer

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer._on_datagram(data, addr)


class ScriptedPeer:
    """One socket, any number of scripted vehicles behind it."""

    def __init__(
        self,
        sysids: list[int],
        *,
        autopilot: int = PX4,
        gcs_port: int | None = None,
        period_s: float = 0.05,
        seed: int = 1,
    ) -> None:
        self.vehicles = {
            s: Vehicle(s, autopilot, mavlink.MAVLink(None, srcSystem=s, srcComponent=1))
            for s in sysids
        }
        self.target: tuple[str, int] | None = ("127.0.0.1", gcs_port) if gcs_port else None
        self.period_s = period_s
        self.rng = random.Random(seed)
        self.inbound = Impairment()
        self.outbound = Impairment()
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self.gcs_heartbeats = 0
        # MAV_CMD -> a scripted answer in place of ACCEPTED-and-the-effect (still recorded)
        self.command_handlers: dict[int, CommandHandler] = {}

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(
            lambda: _Proto(self), local_addr=("127.0.0.1", 0)
        )
        self._tasks.append(asyncio.create_task(self._stream()))

    async def stop(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self.transport:
            self.transport.close()

    # --- outbound -----------------------------------------------------------------------------
    def send(self, v: Vehicle, msg: Any, *, raw_patch: tuple[int, bytes] | None = None) -> None:
        if v.silent or self.target is None or self.transport is None:
            return
        data = bytes(msg.pack(v.mav))
        v.mav.seq = (v.mav.seq + 1) % 256  # pack() alone does not count
        if raw_patch is not None:  # the peer finishes its frames as the ground station does
            frame = wire.parse(data)
            assert frame is not None
            data = wire.finish(frame.with_payload(*raw_patch))
        imp = self.outbound
        if imp.drop_next[msg.get_type()] > 0:
            imp.drop_next[msg.get_type()] -= 1
            return
        if self.rng.random() < imp.loss:
            return
        copies = 2 if self.rng.random() < imp.duplicate else 1
        for _ in range(copies):
            delay = imp.delay_s + self.rng.random() * imp.jitter_s
            if delay > 0:
                asyncio.get_running_loop().call_later(delay, self._sendto, data)
            else:
                self._sendto(data)

    def _sendto(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing() and self.target:
            self.transport.sendto(data, self.target)

    async def _stream(self) -> None:
        tick = 0
        while True:
            for v in self.vehicles.values():
                self._telemetry(v, tick)
            tick += 1
            await asyncio.sleep(self.period_s)

    def _telemetry(self, v: Vehicle, tick: int) -> None:
        if v.frozen:
            return
        base = 1 | (128 if v.armed else 0)
        self.send(v, v.mav.heartbeat_encode(v.vehicle_type, v.autopilot, base, v.custom_mode, 4))
        lat, lon = round(v.lat_deg * 1e7), round(v.lon_deg * 1e7)
        alt_mm = round((HOME[2] + v.alt_rel_m) * 1000)
        self.send(
            v,
            v.mav.global_position_int_encode(
                tick * 50, lat, lon, alt_mm, round(v.alt_rel_m * 1000), 0, 0, 0, 9000
            ),
        )
        self.send(v, v.mav.extended_sys_state_encode(0, v.landed_state))
        self.send(v, v.mav.sys_status_encode(0x20, 0x20, 0x20, 0, 16000, 150, 80, 0, 0, 0, 0, 0, 0))
        if tick % 5 == 0:
            self.send(v, v.mav.gps_raw_int_encode(0, 3, lat, lon, alt_mm, 80, 120, 0, 0, 12))
            q = [1.0, 0.0, 0.0, 0.0]
            home = v.mav.home_position_encode(
                round(HOME[0] * 1e7),
                round(HOME[1] * 1e7),
                round(HOME[2] * 1000),
                0,
                0,
                0,
                q,
                0,
                0,
                0,
            )
            self.send(v, home)

    # --- inbound ------------------------------------------------------------------------------
    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.target is None:
            self.target = addr  # listen mode: answer whoever talks to us
        self.parser.buf = bytearray()
        self.parser.buf_index = 0
        for msg in self.parser.parse_buffer(data) or ():
            if isinstance(msg, mavlink.MAVLink_bad_data):
                continue
            kind = msg.get_type()
            imp = self.inbound
            if imp.drop_next[kind] > 0:
                imp.drop_next[kind] -= 1
                continue
            if self.rng.random() < imp.loss:
                continue
            if kind == "HEARTBEAT":
                self.gcs_heartbeats += 1
                continue
            target = getattr(msg, "target_system", 0)
            for v in self.vehicles.values():
                if target in (0, v.sysid) and not v.silent:
                    v.received[kind] += 1
                    self._handle(v, msg)

    def _handle(self, v: Vehicle, msg: Any) -> None:
        handler: Callable[[Vehicle, Any], None] | None = getattr(
            self, f"_on_{msg.get_type().lower()}", None
        )
        if handler is not None:
            handler(v, msg)

    def _on_command_long(self, v: Vehicle, msg: Any) -> None:
        v.commands.append((msg.command, msg.confirmation))
        v.events.append(f"cmd {msg.command}")
        handler = self.command_handlers.get(msg.command)
        if handler is not None:
            handler(v, msg)
            return
        script = v.ack_script.get(msg.command)
        result = script.pop(0) if script else ACCEPTED
        if result == ACCEPTED:
            self._apply(v, msg)
        ack = v.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), 0)
        self.send(v, ack)

    def ack(self, v: Vehicle, msg: Any, result: int, text: bytes = b"") -> None:
        """COMMAND_ACK ``result`` for ``msg``, and a STATUSTEXT reason after it if given."""
        self.send(v, v.mav.command_ack_encode(msg.command, result, 0, 0, msg.get_srcSystem(), 0))
        if text:
            self.send(v, v.mav.statustext_encode(2, text))

    def _apply(self, v: Vehicle, msg: Any) -> None:
        if msg.command == 400:
            v.armed = msg.param1 == 1
        elif msg.command == 176:
            if v.autopilot == PX4:
                v.custom_mode = (int(msg.param2) << 16) | (int(msg.param3) << 24)
            else:
                v.custom_mode = int(msg.param2)
        elif msg.command == 22:
            v.landed_state = 2
            v.alt_rel_m = msg.param7 - HOME[2] if v.autopilot == PX4 else msg.param7

    def _on_set_position_target_global_int(self, v: Vehicle, msg: Any) -> None:
        v.setpoints.append(msg)
        v.events.append("sp")
        if v.armed:
            v.lat_deg, v.lon_deg = msg.lat_int * 1e-7, msg.lon_int * 1e-7
            v.alt_rel_m = msg.alt if msg.coordinate_frame == 6 else msg.alt - HOME[2]
            v.landed_state = 2 if v.alt_rel_m > 0.5 else v.landed_state

    def _on_set_position_target_local_ned(self, v: Vehicle, msg: Any) -> None:
        v.setpoints.append(msg)
        v.events.append("sp")

    def _param_value(self, v: Vehicle, name: str) -> None:
        raw, ptype = v.params[name]
        index = sorted(v.params).index(name)
        msg = v.mav.param_value_encode(name.encode(), 0.0, ptype, len(v.params), index)
        self.send(v, msg, raw_patch=(0, raw))

    def _on_param_request_read(self, v: Vehicle, msg: Any) -> None:
        if msg.param_id in v.params:
            self._param_value(v, msg.param_id)

    def _on_param_set(self, v: Vehicle, msg: Any) -> None:
        name = msg.param_id
        if name not in v.params:
            return
        if name not in v.read_only:
            v.params[name] = (raw_payload(msg)[:4], msg.param_type)
        self._param_value(v, name)

    def _on_mission_count(self, v: Vehicle, msg: Any) -> None:
        mt = msg.mission_type
        src = msg.get_srcSystem()
        if mt in v.mission_result:
            self.send(v, v.mav.mission_ack_encode(src, 0, v.mission_result[mt], mt))
            return
        if v.gives_up > 0:
            v.gives_up -= 1
            self.send(v, v.mav.mission_ack_encode(src, 0, 15, mt))  # OPERATION_CANCELLED
            return
        if v.cancel_on_busy_count and mt in v._upload:
            del v._upload[mt]
            self.send(v, v.mav.mission_ack_encode(src, 0, 15, mt))  # OPERATION_CANCELLED
            return
        v._upload[mt] = (msg.count, [None] * msg.count)
        if msg.count == 0:
            v.missions[mt] = []
            self.send(v, v.mav.mission_ack_encode(src, 0, 0, mt))
            return
        self.send(v, v.mav.mission_request_int_encode(src, 0, 0, mt))

    def _on_mission_item_int(self, v: Vehicle, msg: Any) -> None:
        mt = msg.mission_type
        src = msg.get_srcSystem()
        if mt not in v._upload:
            if v.error_on_stray_item:
                self.send(v, v.mav.mission_ack_encode(src, 0, 1, mt))  # MAV_MISSION_ERROR
            return
        count, items = v._upload[mt]
        if msg.seq >= count:
            return
        items[msg.seq] = msg
        missing = [i for i, it in enumerate(items) if it is None]
        if missing:
            self.send(v, v.mav.mission_request_int_encode(src, 0, missing[0], mt))
        else:
            v.missions[mt] = items
            del v._upload[mt]
            self.send(v, v.mav.mission_ack_encode(src, 0, 0, mt))
