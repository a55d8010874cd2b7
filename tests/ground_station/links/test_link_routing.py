"""One endpoint, many system ids: routing, reply addresses, statistics, the packet hook."""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from support.link_peer import ARDUPILOT, Connect, eventually, run_virtual

from ground_station.links import LinkConfig, MavlinkConnection, PacketDirection
from ground_station.tlog import TlogWriter, read_tlog

pytestmark = pytest.mark.integration

FAST = LinkConfig(heartbeat_period_s=0.1, command_timeout_s=0.3, command_retries=3)


def _url(port: int) -> str:
    return f"udpin://127.0.0.1:{port}"


def test_multiplexed_sysids_behind_one_address(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, [1, 2, 3], autopilot=ARDUPILOT) as (conn, mux):
            assert conn.vehicles() == [1, 2, 3]
            async with conn.link(2) as link:
                await link.arm()
            assert [v.armed for v in mux.vehicles.values()] == [False, True, False]
            assert mux.vehicles[1].commands == mux.vehicles[3].commands == []
            assert conn.link(1).latest().sysid == 1
            assert not conn.link(1).latest().armed
            assert conn.link(2).latest().armed

    run_virtual(body())


def test_each_vehicle_is_answered_at_its_own_address(
    make_peer: Callable[..., Any], udp_port: int
) -> None:
    async def body() -> None:
        async with (
            MavlinkConnection(_url(udp_port), config=FAST) as conn,
            make_peer([1], gcs_port=udp_port) as a,
            make_peer([2], gcs_port=udp_port) as b,
        ):
            assert await conn.wait_vehicles(2, timeout_s=5) == [1, 2]
            await conn.link(1).arm()
            await conn.link(2).arm()
            # Every COMMAND_LONG reached only the socket of its vehicle.
            assert a.vehicles[1].received["COMMAND_LONG"] == 1
            assert b.vehicles[2].received["COMMAND_LONG"] == 1
            # Both hear our heartbeat (sent to every known address).
            await eventually(lambda: a.gcs_heartbeats > 2 and b.gcs_heartbeats > 2)

    run_virtual(body())


def test_loss_duplicates_and_reordering_are_counted_and_ignored(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, period_s=0.01, seed=3) as (conn, peer):
            peer.outbound.loss = 0.2
            peer.outbound.duplicate = 0.2
            peer.outbound.jitter_s = 0.03  # later packets overtake earlier ones
            link = conn.link(1)
            await link.wait_until(lambda t: t.link.received > 600, timeout_s=20, what="traffic")
            stats = link.latest().link
            assert stats.duplicates > 0
            assert stats.late > 0
            # Overtaken packets first look like gaps, then fill them when they arrive late:
            # the estimate lands near the 20 % really dropped.
            assert 0.12 < stats.loss_fraction < 0.3
            # Commands still work on this link.
            await link.arm()
            assert link.latest().armed

    run_virtual(body(), timeout_s=40)


def test_packet_hook_sees_every_packet_both_ways(
    make_peer: Callable[..., Any], udp_port: int
) -> None:
    async def body() -> None:
        seen: list[tuple[PacketDirection, float, bytes]] = []
        async with (
            MavlinkConnection(
                _url(udp_port), config=FAST, packet_sink=lambda d, t, raw: seen.append((d, t, raw))
            ) as conn,
            make_peer([1], gcs_port=udp_port),
        ):
            await conn.wait_vehicles(1, 5)
            await conn.link(1).arm()
            out = [raw for d, _, raw in seen if d is PacketDirection.OUT]
            assert len(out) == conn.packets_out
            parser = mavlink.MAVLink(None)
            types_out = {parser.parse_buffer(raw)[0].get_type() for raw in out}
            assert {"HEARTBEAT", "COMMAND_LONG"} <= types_out
            ins = [raw for d, _, raw in seen if d is PacketDirection.IN]
            assert any(parser.parse_buffer(raw)[0].get_type() == "COMMAND_ACK" for raw in ins)
            assert all(t > 1.6e9 for _, t, _ in seen)  # UNIX seconds, as a tlog wants

    run_virtual(body())


def test_a_failing_packet_hook_never_breaks_the_link(
    make_peer: Callable[..., Any], udp_port: int
) -> None:
    async def body() -> None:
        def broken(direction: PacketDirection, t: float, raw: bytes) -> None:
            raise OSError("disk full")

        async with (
            MavlinkConnection(_url(udp_port), config=FAST, packet_sink=broken) as conn,
            make_peer([1], gcs_port=udp_port),
        ):
            await conn.wait_vehicles(1, 5)
            await conn.link(1).arm()

    run_virtual(body())


def test_reflected_own_packets_and_other_ground_stations_are_not_vehicles(udp_port: int) -> None:
    async def body() -> None:
        async with MavlinkConnection(_url(udp_port), config=FAST) as conn:
            loop = asyncio.get_running_loop()
            transport, _ = await loop.create_datagram_endpoint(
                asyncio.DatagramProtocol, local_addr=("127.0.0.1", 0)
            )
            try:
                ours = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
                qgc = mavlink.MAVLink(None, srcSystem=254, srcComponent=190)
                camera = mavlink.MAVLink(None, srcSystem=7, srcComponent=100)
                for mav, kind, autopilot in ((ours, 6, 8), (qgc, 6, 8), (camera, 30, 8)):
                    hb = mav.heartbeat_encode(kind, autopilot, 0, 0, 4).pack(mav)
                    transport.sendto(hb, ("127.0.0.1", udp_port))
                await eventually(lambda: conn.datagrams_in >= 3)
                assert conn.own_echoes == 1
                assert conn.vehicles() == []
            finally:
                transport.close()

    run_virtual(body())


def test_strangers_get_no_heartbeats_only_vehicles_do(
    make_peer: Callable[..., Any], udp_port: int
) -> None:
    """Any packet from a new address used to earn it our HEARTBEATs (a reflector for spoofed
    sources): only an autopilot's HEARTBEAT makes an address a destination."""

    async def body() -> None:
        loop = asyncio.get_running_loop()
        async with MavlinkConnection(_url(udp_port), config=FAST) as conn:
            strangers = []
            for sysid, kind, autopilot in ((40, 6, 8), (41, 30, 8)):  # a GCS, a camera
                got: list[bytes] = []
                transport, _ = await loop.create_datagram_endpoint(
                    lambda got=got: _Collect(got), local_addr=("127.0.0.1", 0)
                )
                mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=100)
                for msg in (mav.heartbeat_encode(kind, autopilot, 0, 0, 4),
                            mav.param_value_encode(b"X", 1.0, 9, 1, 0),
                            mav.statustext_encode(6, b"hello")):  # fmt: skip
                    transport.sendto(msg.pack(mav), ("127.0.0.1", udp_port))
                strangers.append((transport, got))
            async with make_peer([1], gcs_port=udp_port) as vehicle:
                await conn.wait_vehicles(1, 5)
                await eventually(lambda: vehicle.gcs_heartbeats > 5)
                await conn.link(1).arm()  # replies and broadcasts flow meanwhile
            for transport, got in strangers:
                transport.close()
                assert got == [], f"{len(got)} packets to a stranger"
            assert conn.vehicles() == [1]

    run_virtual(body())


class _Collect(asyncio.DatagramProtocol):
    def __init__(self, got: list[bytes]) -> None:
        self.got = got

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.got.append(data)


def test_telemetry_iterator_yields_fresh_snapshots(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, [5]) as (conn, peer), conn.link(5) as link:
            it = aiter(link.telemetry())
            first = await anext(it)
            assert first.sysid == 5
            peer.vehicles[5].armed = True
            while not (snap := await anext(it)).armed:
                pass
            assert snap.armed
            assert link.latest().link.received >= snap.link.received

    run_virtual(body())


def test_packet_hook_feeds_a_tlog_writer(
    make_peer: Callable[..., Any], udp_port: int, tmp_path: Path
) -> None:
    """The hook's arguments fit TlogWriter as is; every packet both ways lands in the file."""

    async def body() -> int:
        with TlogWriter(tmp_path / "mission.tlog") as tlog:
            sink = lambda d, t_s, raw: tlog.write(raw, round(t_s * 1e6))  # noqa: E731
            async with (
                MavlinkConnection(_url(udp_port), config=FAST, packet_sink=sink) as conn,
                make_peer([1], gcs_port=udp_port),
            ):
                await conn.wait_vehicles(1, 5)
                await conn.link(1).arm()
            return int(tlog.records_written)

    written = run_virtual(body())
    records = list(read_tlog(tmp_path / "mission.tlog", decode=("COMMAND_LONG", "COMMAND_ACK")))
    assert len(records) == written > 0
    kinds = {r.msg.get_type() for r in records if r.msg is not None}
    assert kinds == {"COMMAND_LONG", "COMMAND_ACK"}
    stamps = [r.timestamp_us for r in records]
    assert stamps == sorted(stamps)
