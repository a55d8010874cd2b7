"""Who the ground station believes: pinned addresses without signing, MAVLink 2 signing
with it, and explicit fleets at discovery. Real UDP on loopback, pymavlink's own signing
on the vehicles' side, one virtual clock for both ends (no test waits on the machine)."""

from __future__ import annotations

import asyncio
import socket
import time
from collections import Counter
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.link_peer import eventually, free_udp_block, run_virtual

from ground_station.executor.fleet import discover
from ground_station.links import (
    LinkConfig,
    LinkTimeoutError,
    MavlinkConnection,
    PacketDirection,
)
from skyrelay.signing import Rejection, Signing, timestamp_at

pytestmark = pytest.mark.integration

KEY = bytes(range(7, 39))
OTHER_KEY = bytes(range(50, 82))
FAST = LinkConfig(heartbeat_period_s=0.1, command_timeout_s=0.3, command_retries=2)
PX4 = 12


class Radio(asyncio.DatagramProtocol):
    """One UDP socket speaking for system ``sysid`` (pymavlink), keeping what it receives."""

    def __init__(self, sysid: int, key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        if key is not None:
            for m in (self.mav, self.rx):
                m.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = timestamp_at(time.time())
        self.got: list[Any] = []
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.got += [m for m in self.rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]

    def send(self, port: int, *msgs: Any) -> None:
        assert self.transport is not None
        self.transport.sendto(b"".join(m.pack(self.mav) for m in msgs), ("127.0.0.1", port))

    def heartbeat(self, mode: int = 0) -> Any:
        return mavlink.MAVLink_heartbeat_message(2, PX4, 0x81, mode, 4, 3)

    def position(self, lat_deg: float) -> Any:
        return mavlink.MAVLink_global_position_int_message(
            1000, round(lat_deg * 1e7), 85455940, 588000, 100000, 0, 0, 0, 0
        )

    def kinds(self) -> Counter[str]:
        return Counter(m.get_type() for m in self.got)


async def _radio(sysid: int, key: bytes | None = None) -> Radio:
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(
        lambda: Radio(sysid, key), local_addr=("127.0.0.1", 0), family=socket.AF_INET
    )
    assert isinstance(proto, Radio)
    return proto


def _conn(port: int, **kw: Any) -> MavlinkConnection:
    return MavlinkConnection(f"udpin://127.0.0.1:{port}", config=FAST,
                             clock=asyncio.get_running_loop().time, **kw)  # fmt: skip


def test_a_pinned_system_id_ignores_what_another_address_says_in_its_name() -> None:
    async def body() -> None:
        port = free_udp_block(1)
        suspected: list[tuple[int, Any, int]] = []
        sink: Counter[PacketDirection] = Counter()
        async with _conn(port, on_suspect=lambda *a: suspected.append(a),
                         packet_sink=lambda d, t, raw: sink.update([d])) as conn:  # fmt: skip
            vehicle, attacker = await _radio(5), await _radio(5)
            vehicle.send(port, vehicle.heartbeat(), vehicle.position(47.0))
            await conn.wait_vehicles(1, 5)
            for k in range(30):  # HEARTBEATs as sysid 5 / component 1, a mode it is not in
                attacker.send(port, attacker.heartbeat(mode=k + 7), attacker.position(10.0))
                vehicle.send(port, vehicle.position(47.0 + k * 1e-6))
                await asyncio.sleep(0.05)
            await eventually(lambda: sum(conn.suspects.values()) >= 60)
            t = conn.telemetry_of(5)
            assert abs(t.position.lat_deg - 47.0) < 0.01, "the attacker's position was believed"
            assert t.custom_mode == 0
            async with conn.link(5) as link:
                with pytest.raises(LinkTimeoutError):  # no simulator behind: no ack
                    await link.request_message("AUTOPILOT_VERSION")
            await eventually(lambda: vehicle.kinds()["COMMAND_LONG"] >= 1)
            assert attacker.kinds()["COMMAND_LONG"] == 0
            assert attacker.kinds()["HEARTBEAT"] == 0  # not even our heartbeats
            assert len(suspected) == 1, "reported once per address per minute"
            assert suspected[0][0] == 5
            assert sink[PacketDirection.REJECTED] == 60

    run_virtual(body())


def test_with_signing_only_the_key_is_believed_and_a_moved_radio_is_followed() -> None:
    async def body() -> None:
        port = free_udp_block(1)
        signing = Signing(KEY, link_id=3, unix_clock=time.time)
        async with _conn(port, signing=signing) as conn:
            vehicle = await _radio(5, KEY)
            vehicle.send(port, vehicle.heartbeat(), vehicle.position(47.0))
            await conn.wait_vehicles(1, 5)
            for key in (None, OTHER_KEY):  # the same address even: the signature decides
                vehicle.mav.signing.secret_key = key
                vehicle.mav.signing.sign_outgoing = key is not None
                vehicle.send(port, vehicle.heartbeat(mode=99), vehicle.position(10.0))
            vehicle.mav.signing.secret_key, vehicle.mav.signing.sign_outgoing = KEY, True
            await eventually(lambda: sum(signing.rejected.values()) >= 4)
            assert conn.telemetry_of(5).custom_mode == 0
            assert signing.rejected[Rejection.UNSIGNED] == 2
            assert signing.rejected[Rejection.BAD_SIGNATURE] == 2
            await eventually(lambda: vehicle.kinds()["HEARTBEAT"] >= 2)
            assert vehicle.rx.signing.goodsig_count == len(vehicle.got)  # all ours signed
            # the radio moves: a new socket, the same key
            moved = await _radio(5, KEY)
            moved.mav.signing.timestamp = vehicle.mav.signing.timestamp + 1
            moved.send(port, moved.heartbeat(), moved.position(47.001))
            await eventually(lambda: conn.telemetry_of(5).position.lat_deg > 47.0005)
            async with conn.link(5) as link:
                with pytest.raises(Exception):  # noqa: B017, PT011
                    await link.request_message("AUTOPILOT_VERSION")
            assert moved.kinds()["COMMAND_LONG"] >= 1
            assert conn.suspects == {}

    run_virtual(body())


def test_an_explicit_fleet_ignores_strangers_heard_first() -> None:
    async def body() -> None:
        port = free_udp_block(1)
        async with _conn(port) as conn:
            fakes = [await _radio(s) for s in range(1, 7)]  # lower ids than the fleet's
            for f in fakes:
                f.send(port, f.heartbeat())
            await conn.wait_vehicles(6, 5)
            real = [await _radio(s) for s in (11, 12, 13)]
            for r in real:
                r.send(port, r.heartbeat())
            await conn.wait_vehicles(9, 5)
            # without the list the strangers, heard first and lower, would be the fleet
            assert [d.sysid for d in await discover([conn], 3, timeout_s=1.0)] == [1, 2, 3]
            found = await discover([conn], 3, timeout_s=5.0, sysids=[11, 12, 13])
            assert [d.sysid for d in found] == [11, 12, 13]
            conn.keep_only({11, 12, 13})
            before = [f.kinds()["HEARTBEAT"] for f in fakes]
            for f in fakes:  # they go on talking: nothing of theirs is believed any more
                f.send(port, f.heartbeat(mode=5))
            await asyncio.sleep(1.0)  # virtual time (run_virtual): ten heartbeat periods
            assert [f.kinds()["HEARTBEAT"] for f in fakes] == before, "strangers still hear us"
            assert all(r.kinds()["HEARTBEAT"] >= 5 for r in real)
            assert conn.others_refused == 6
            assert conn.telemetry_of(1).custom_mode == 0

    run_virtual(body())


def test_a_fresh_ground_station_refuses_an_old_signed_recording() -> None:
    """Nothing sent or believed yet: the clock alone says a minute-old stream is a replay."""

    async def body() -> None:
        port = free_udp_block(1)
        signing = Signing(KEY, unix_clock=time.time)
        async with _conn(port, signing=signing) as conn:
            old = await _radio(5, KEY)
            old.mav.signing.timestamp = timestamp_at(time.time() - 3600.0)  # recorded an hour ago
            for _ in range(5):
                old.send(port, old.heartbeat(), old.position(47.0))
            await eventually(lambda: signing.rejected[Rejection.REPLAY] >= 10)
            assert conn.vehicles() == []
            assert signing.accepted == 0

    run_virtual(body())


def test_a_frame_believed_on_one_endpoint_is_a_replay_on_another() -> None:
    async def body() -> None:
        base = free_udp_block(2)
        first = Signing(KEY, link_id=0, unix_clock=time.time)
        async with _conn(base, signing=first) as a, _conn(base + 1, signing=first.sibling(1)):
            vehicle = await _radio(5, KEY)
            frame = vehicle.heartbeat().pack(vehicle.mav)
            assert vehicle.transport is not None
            vehicle.transport.sendto(frame, ("127.0.0.1", base))
            await a.wait_vehicles(1, 5)
            relay = await _radio(9)  # someone who captured it sends it to the other endpoint
            assert relay.transport is not None
            relay.transport.sendto(frame, ("127.0.0.1", base + 1))
            await eventually(lambda: first.rejected[Rejection.REPLAY] == 1)
            assert first.accepted == 1

    run_virtual(body())


def test_one_system_id_on_two_endpoints_is_flown_where_its_frames_come_from() -> None:
    async def body() -> None:
        base = free_udp_block(2)
        async with _conn(base) as a, _conn(base + 1) as b:
            vehicle, stray = await _radio(2), await _radio(2)
            stray.send(base, stray.heartbeat())  # one spoofed HEARTBEAT on endpoint a
            for _ in range(20):
                vehicle.send(base + 1, vehicle.heartbeat(), vehicle.position(47.0))
                await asyncio.sleep(0.02)
            found = await discover([a, b], 1, timeout_s=5.0, sysids=[2])
            assert [(d.sysid, d.endpoint_index) for d in found] == [(2, 1)]

    run_virtual(body())
