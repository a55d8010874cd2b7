"""One asyncio UDP socket carrying MAVLink for any number of system ids.

``MavlinkConnection`` parses every datagram (``MavlinkCodec``), drops repeated packets per
sender (``SequenceTracker``), and routes each message by source system id to a
``SystemChannel`` (``channel.py``): the channel's ``TelemetryTracker`` and whatever
``Subscription``s the links have armed (a late, overtaken copy of streamed state is kept
from the tracker). For ``udpout`` packets go to the configured host. For ``udpin``
endpoints a system's address is *pinned* by the first HEARTBEAT of its autopilot (a
MAVProxy or radio multiplexer may carry many systems, each at its own address): frames
that claim that system id from any other address never change where commands go and
never reach its channel; they are counted (``suspects``) and reported through
``on_suspect(sysid, address, count)`` at most once per address per minute. With
``signing`` a vehicle's signed frames prove who it is, so its address follows them (a
radio that moved); every frame is then checked (``skyrelay.signing``) and one that is
unsigned, wrongly signed or replayed reaches nothing but the packet sink (as
``REJECTED``). Our GCS HEARTBEAT goes out every ``heartbeat_period_s`` to every vehicle's
address, and at once to a new one (for udpout at once, so that the far end learns ours).

Every packet in and out is handed to ``packet_sink(direction, unix_time_s, raw)`` if one
is given (a tlog writer). It runs on the event loop, so it must not block; an exception
in it is logged once and never breaks the link.

A second MAVLink stack riding this socket (the MAVSDK backend) reads every accepted
packet through ``raw_tap`` and sends through ``send_raw``, which routes its packets by
target system and puts them under our sequence numbering.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
import time
from collections.abc import Callable
from enum import StrEnum

from ground_station.links import messages, wire
from ground_station.links.channel import Address, Message, Subscription, SystemChannel
from ground_station.links.codec import MavlinkCodec
from ground_station.links.config import LinkConfig
from ground_station.links.endpoint import Endpoint, EndpointMode, parse_endpoint
from ground_station.links.errors import EndpointError, LinkTimeoutError
from ground_station.links.link_base import LinkRegistry
from ground_station.links.pymavlink_link import PymavlinkLink
from ground_station.links.types import Telemetry
from skyrelay.lockstep import open_udp
from skyrelay.signing import Signing

__all__ = ["MavlinkConnection", "PacketDirection", "PacketSink", "Subscription", "SystemChannel"]


class PacketDirection(StrEnum):
    IN = "in"
    OUT = "out"
    REJECTED = "rejected"  # in, but not believed: its signature fails, or it claims a pinned id


SUSPECT_REPORT_S = 60.0  # one on_suspect per address per this many seconds of the clock
SUSPECT_REPORTS_PER_ID = 5  # and at most this many per system id in that time
SUSPECTS_KEPT = 1024  # (sysid, address) pairs counted apart; beyond, by system id


PacketSink = Callable[[PacketDirection, float, bytes], None]
SuspectHandler = Callable[[int, "Address", int], None]  # (sysid, address, frames so far)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, owner: MavlinkConnection) -> None:
        self._owner = owner

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._owner._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP "port unreachable" while the far end is not up yet: normal, keep going.
        self._owner.logger.debug("%s: socket error %s", self._owner.endpoint, exc)


class MavlinkConnection:
    """An open MAVLink UDP endpoint: ``async with MavlinkConnection("udpin://0.0.0.0:14540")``."""

    def __init__(
        self,
        endpoint: Endpoint | str,
        *,
        config: LinkConfig | None = None,
        packet_sink: PacketSink | None = None,
        clock: Callable[[], float] = time.monotonic,
        wall_clock: Callable[[], float] = time.time,
        logger: logging.Logger | None = None,
        signing: Signing | None = None,
        on_suspect: SuspectHandler | None = None,
    ) -> None:
        self.endpoint = parse_endpoint(endpoint) if isinstance(endpoint, str) else endpoint
        self.config = config or LinkConfig()
        self.logger = logger or logging.getLogger(__name__)
        self._sink = packet_sink
        self._sink_failed = False
        self._handler_failed = False
        self._clock = clock
        self._wall_clock = wall_clock
        self.codec = MavlinkCodec(self.config.gcs_sysid, self.config.gcs_compid, signing)
        self.signing = signing
        # frames claiming a pinned system id from elsewhere: (sysid, address) -> count
        self.suspects: dict[tuple[int, Address], int] = {}
        self._suspect_reported: dict[tuple[int, Address], float] = {}
        self._reports_by_id: dict[int, list[float]] = {}
        self.on_suspect = on_suspect
        self._flown: frozenset[int] | None = None  # keep_only(): the system ids believed here
        self.others_refused = 0
        self._channels: dict[int, SystemChannel] = {}
        self._transport: asyncio.DatagramTransport | None = None
        self._remote: Address | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._vehicle_found = asyncio.Event()
        self._links: LinkRegistry[PymavlinkLink] = LinkRegistry(self._make_link)
        self._start_s = clock()
        self.datagrams_in = self.packets_out = self.own_echoes = 0
        # Every accepted packet (not duplicates, not our own echoes), for another stack.
        self.raw_tap: Callable[[bytes], None] | None = None
        self._tap_failed = False

    # --- lifetime ---------------------------------------------------------------------------
    async def __aenter__(self) -> MavlinkConnection:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.mode is EndpointMode.UDPIN:
                transport, _ = await open_udp(
                    lambda: _Protocol(self), local_addr=(ep.host, ep.port), family=socket.AF_INET
                )
            else:
                infos = await loop.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)
                ipv4 = [i for i in infos if i[0] == socket.AF_INET]
                if not ipv4:
                    raise OSError(f"no IPv4 address for {ep.host}")
                self._remote = (str(ipv4[0][4][0]), int(ipv4[0][4][1]))
                transport, _ = await open_udp(
                    lambda: _Protocol(self), local_addr=("0.0.0.0", 0), family=socket.AF_INET
                )
        except OSError as exc:
            raise EndpointError(
                f"cannot open MAVLink endpoint {ep}: {exc.strerror or exc}",
                command="open",
                result="OPEN_FAILED",
            ) from exc
        self._transport = transport
        self._tasks.append(asyncio.create_task(self._heartbeat_loop(), name=f"gcs-hb {ep}"))

    async def close(self) -> None:
        await self._links.close_all()
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        self._tasks.clear()
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    @property
    def local_port(self) -> int:
        if self._transport is None:
            raise RuntimeError("connection is not open")
        return int(self._transport.get_extra_info("sockname")[1])

    # --- vehicles ---------------------------------------------------------------------------
    def vehicles(self) -> list[int]:
        """System ids from which an autopilot HEARTBEAT has been heard, ascending."""
        return sorted(s for s, ch in self._channels.items() if ch.tracker.is_vehicle)

    async def wait_vehicles(self, count: int = 1, timeout_s: float = 10.0) -> list[int]:
        """Wait until ``count`` vehicles have sent a HEARTBEAT; LinkTimeoutError otherwise."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while len(self.vehicles()) < count:
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise LinkTimeoutError(
                    f"{self.endpoint}: heard {len(self.vehicles())} of {count} vehicles "
                    f"({self.vehicles()}) within {timeout_s:g} s",
                    command="wait_vehicles",
                )
            self._vehicle_found.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._vehicle_found.wait(), remaining)
        return self.vehicles()

    def channel(self, sysid: int) -> SystemChannel:
        ch = self._channels.get(sysid)
        if ch is None:
            ch = self._channels[sysid] = SystemChannel(sysid, self._clock)
        return ch

    def link(self, sysid: int) -> PymavlinkLink:
        """The ``PymavlinkLink`` of one system id on this endpoint (one object per sysid)."""
        return self._links.get(sysid)

    def _make_link(self, sysid: int) -> PymavlinkLink:
        return PymavlinkLink(self, sysid)

    def release(self, sysid: int) -> None:
        self._links.forget(sysid)

    def keep_only(self, sysids: set[int] | frozenset[int]) -> None:
        """From now on believe only these system ids here (the fleet flown on this
        endpoint, once discovery has chosen it): frames of any other, a stray vehicle's or
        one that claims a fleet member's id on the wrong endpoint, are refused."""
        self._flown = frozenset(sysids)

    # --- wire -------------------------------------------------------------------------------
    def boot_ms(self) -> int:
        # rounded, not truncated: on a virtual clock t = k * tick lands a hair either side
        # of a whole millisecond, and which side must not depend on the run
        return round((self._clock() - self._start_s) * 1000)

    def send(
        self, sysid: int | None, msg: Message, *, raw: tuple[int, bytes] | None = None
    ) -> None:
        """Send to one system (its address) or, with ``sysid=None``, to every vehicle's."""
        if self._transport is None:
            raise RuntimeError(f"{self.endpoint} is not open")
        for addr in self._destinations(sysid):
            data = self.codec.encode(msg, addr, raw=raw)
            self._emit(PacketDirection.OUT, data)
            self._transport.sendto(data, addr)
            self.packets_out += 1

    def send_raw(self, packet: bytes) -> Message | None:
        """Send a packet another stack built in our name: to the system it targets (to every
        vehicle's address if it targets none), re-stamped with our sequence numbers. Returns
        the packet decoded (None if it is not one our dialect knows)."""
        if self._transport is None:
            raise RuntimeError(f"{self.endpoint} is not open")
        decoded = self.codec.decode(packet)
        msg = decoded[0] if decoded else None
        target = getattr(msg, "target_system", 0)
        sysid = target if target and target in self._channels else None
        for addr in self._destinations(sysid):
            data = self.codec.restamp(packet, addr)
            self._emit(PacketDirection.OUT, data)
            self._transport.sendto(data, addr)
            self.packets_out += 1
        return msg

    def _destinations(self, sysid: int | None) -> list[Address]:
        if self._remote is not None:
            return [self._remote]
        if sysid is not None:
            if self._flown is not None and sysid not in self._flown:
                return []
            addr = self._channels[sysid].address if sysid in self._channels else None
            return [addr] if addr is not None else []
        # to everyone: every vehicle's address (once the fleet is known, the fleet's), and no
        # other (a stranger that sends us a packet, spoofed or not, gets nothing back)
        flown = self._flown
        return list(
            {
                ch.address
                for sid, ch in self._channels.items()
                if ch.address is not None
                and ch.tracker.is_vehicle
                and (flown is None or sid in flown)
            }
        )

    def _emit(self, direction: PacketDirection, raw: bytes) -> None:
        if self._sink is None:
            return
        try:
            self._sink(direction, self._wall_clock(), raw)
        except Exception:
            if not self._sink_failed:
                self.logger.exception("%s: packet sink failed (reported once)", self.endpoint)
                self._sink_failed = True

    def _on_datagram(self, data: bytes, addr: Address) -> None:
        self.datagrams_in += 1
        for msg in self.codec.decode(data):
            try:
                self._on_message(msg, addr)
            except Exception:
                # A frame with a valid CRC can still carry nonsense; it must not stop the link.
                self.codec.bad_packets += 1
                if not self._handler_failed:
                    self._handler_failed = True
                    self.logger.exception(
                        "%s: could not handle %s (reported once)", self.endpoint, msg.get_type()
                    )

    def _on_message(self, msg: Message, addr: Address) -> None:
        raw = msg.get_msgbuf()
        seq, sysid, compid = wire.header_fields(raw)
        if (sysid, compid) == (self.config.gcs_sysid, self.config.gcs_compid):
            self._emit(PacketDirection.IN, bytes(raw))
            self.own_echoes += 1  # a multiplexer reflecting our packets back
            return
        signing = self.signing
        if signing is not None and signing.check(raw, sysid, compid, msg.get_msgId()) is not None:
            self._emit(PacketDirection.REJECTED, bytes(raw))
            return
        if self._flown is not None and sysid not in self._flown:
            self._emit(PacketDirection.REJECTED, bytes(raw))
            self.others_refused += 1
            return
        ch = self._channels.get(sysid)
        pinned = ch.address if ch is not None and self._remote is None else None
        moved = False
        if pinned is not None and addr != pinned:
            assert ch is not None
            if signing is None or compid != ch.tracker.autopilot_compid:
                self._emit(PacketDirection.REJECTED, bytes(raw))
                self._suspect(sysid, addr)
                return
            moved = True  # signed with our key by the vehicle itself: its radio moved
        self._emit(PacketDirection.IN, bytes(raw))
        if sysid == 0:
            return
        ch = ch or self.channel(sysid)
        crc = msg.get_crc()
        verdict = ch.check(compid, seq, crc if crc is not None else hash(bytes(raw)))
        if not (verdict.accept or verdict.late):
            return  # a duplicate
        ch.dispatch(msg, late=verdict.late)
        if ch.tracker.is_vehicle and (moved or ch.address is None):
            if moved and pinned is not None:
                self.logger.warning("%s: vehicle %d moved from %s:%d to %s:%d (signed)",
                                    self.endpoint, sysid, *pinned, *addr)  # fmt: skip
            ch.address = addr  # pinned by its autopilot's HEARTBEAT (or followed, signed)
            self._greet(addr)  # a vehicle, new or at a new address: never a stranger
        if self.raw_tap is not None:
            self._tap(bytes(raw))
        if ch.became_vehicle:
            self.logger.info("%s: vehicle %d found at %s:%d", self.endpoint, sysid, *addr)
            self._vehicle_found.set()

    def _suspect(self, sysid: int, addr: Address) -> None:
        key = (sysid, addr)
        if key in self.suspects or len(self.suspects) < SUSPECTS_KEPT:
            self.suspects[key] = self.suspects.get(key, 0) + 1
        else:  # a sender rotating its port: counted by system id only, memory bounded
            key = (sysid, ("*", 0))
            self.suspects[key] = self.suspects.get(key, 0) + 1
        count = self.suspects[key]
        now = self._clock()
        reported = self._suspect_reported
        last = reported.get((sysid, addr))
        if last is not None and now - last < SUSPECT_REPORT_S:
            return
        recent = [t for t in self._reports_by_id.get(sysid, ()) if now - t < SUSPECT_REPORT_S]
        if len(recent) >= SUSPECT_REPORTS_PER_ID:
            return  # many addresses at once: a few reports a minute per id say it
        self._reports_by_id[sysid] = [*recent, now]
        if len(reported) >= SUSPECTS_KEPT:
            self._suspect_reported = reported = {
                k: t for k, t in reported.items() if now - t < SUSPECT_REPORT_S
            }
        reported[(sysid, addr)] = now
        pinned = self._channels[sysid].address or ("?", 0)
        self.logger.warning("%s: %s:%d claims to be system %d, pinned at %s:%d (%d frames "
                            "ignored)", self.endpoint, *addr, sysid, *pinned, count)  # fmt: skip
        if self.on_suspect is not None:
            try:
                self.on_suspect(sysid, addr, count)
            except Exception:
                self.logger.exception("%s: on_suspect failed", self.endpoint)

    def _tap(self, raw: bytes) -> None:
        assert self.raw_tap is not None
        try:
            self.raw_tap(raw)
        except Exception:
            if not self._tap_failed:
                self._tap_failed = True
                self.logger.exception("%s: raw tap failed (reported once)", self.endpoint)

    def _greet(self, addr: Address) -> None:
        """Our HEARTBEAT at once to a new address, so a vehicle knows its GCS without delay."""
        if self._transport is None or self._remote is not None:
            return
        data = self.codec.encode(messages.gcs_heartbeat(), addr)
        self._emit(PacketDirection.OUT, data)
        self._transport.sendto(data, addr)
        self.packets_out += 1

    async def _heartbeat_loop(self) -> None:
        period = self.config.heartbeat_period_s
        msg = messages.gcs_heartbeat()
        while True:
            try:
                self.send(None, msg)
            except (OSError, RuntimeError) as exc:
                self.logger.warning("%s: heartbeat not sent: %s", self.endpoint, exc)
            await asyncio.sleep(period)

    def telemetry_of(self, sysid: int) -> Telemetry:
        return self.channel(sysid).snapshot()

    def clock(self) -> float:
        return self._clock()
