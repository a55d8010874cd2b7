"""The emulator's sockets: a UDP forwarder between the ground station and the fleet.

For vehicle k (1..N) the emulator holds two sockets, one facing the vehicle and one facing
the ground station, so that each side sees what it would see without it: one MAVLink
peer per port, as PX4 SITL instances are.

* Vehicle side, ``vehicles = udpin://HOST:P`` (the default): vehicle k sends to
  ``HOST:P+k-1`` (``skyrelay sim --base-port P``) and is answered from there.
  ``udpout://HOST:P``: vehicle k listens on ``HOST:P+k-1`` (``skyrelay sim --listen``,
  or real SITL instances) and is written to first.
* Ground-station side, ``gcs = udpout://HOST:G`` (the default): the emulator sends
  vehicle k's traffic to ``HOST:G+k-1``, where the ground station listens
  (``skyrelay gcs --vehicle udpin://HOST:G+k-1``). ``udpin://HOST:G``: the emulator
  listens on ``HOST:G+k-1`` for a ground station that connects out (udpout).

Every datagram is a packet of the radio: the network (``netem.network``)
says whether and when it arrives; the vehicle's own datagrams also tell the network
where the vehicle is. A datagram is handed over only if the vehicle still has a route
when its latency is over (one whose route broke meanwhile is dropped, and recounted for
that reason); ``delivered_without_route`` audits the hand-over itself: datagrams sent to
a side for a vehicle without a route at that moment, which must stay 0.
Simulated time runs ``speedup`` times faster than the wall clock, so a latency of L
simulated seconds is L / speedup on the wall; in lockstep (``NetemConfig.lockstep``) the
emulator is a member of the clock protocol and every time here is the shared virtual
clock's (its sockets are the world's, its latencies virtual timers). This module is the
only one here with sockets or clocks.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self, cast

import numpy as np

from ground_station.links import Endpoint, EndpointMode
from netem.network import Direction, Network, Outcome
from planner import GeoOrigin, Mission
from skyrelay.clock import check_speedup
from skyrelay.lockstep import LockstepLoop, Participant, open_udp

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True, eq=False)
class NetemConfig:
    """What the emulator needs; built by the CLI or by ``skyrelay sil``."""

    mission: Mission
    count: int
    vehicles: Endpoint
    gcs: Endpoint
    speedup: float = 1.0
    seed: int | None = None  # None: the mission's seed
    origin: GeoOrigin | None = None  # overrides the mission's (for a frame without one)
    stale_after_s: float = 3.0  # simulated seconds without a position: out of the graph
    refresh_s: float = 0.1  # simulated seconds between recomputations of the graph
    lockstep: tuple[str, int] | None = None  # the clock to join (host, TCP port)

    def __post_init__(self) -> None:
        if not 1 <= self.count <= 250:
            raise ValueError(f"count must be within 1..250, got {self.count}")
        check_speedup(self.speedup)
        for side in (self.vehicles, self.gcs):
            if side.port + self.count - 1 > 65535:
                raise ValueError(
                    f"{side}: ports {side.port}..{side.port + self.count - 1} do not fit"
                )

    def network(self) -> Network:
        seed = self.mission.seed if self.seed is None else self.seed
        return Network(
            self.mission,
            self.count,
            rng=np.random.default_rng([seed, 0x4E45]),  # "NE": apart from PSO's streams
            origin=self.origin,
            stale_after_s=self.stale_after_s,
            refresh_s=self.refresh_s,
        )


class _Side(asyncio.DatagramProtocol):
    """One socket; remembers its peer (fixed for udpout, learned for udpin)."""

    def __init__(self, on_packet: Callable[[bytes], None], peer: tuple[str, int] | None):
        self.on_packet = on_packet
        self.peer = peer
        self.fixed = peer is not None
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.fixed:
            self.peer = addr
        self.on_packet(data)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        log.debug("socket error: %s", exc)

    def send(self, data: bytes) -> bool:
        transport, peer = self.transport, self.peer
        if transport is None or peer is None or transport.is_closing():
            return False
        transport.sendto(data, peer)
        return True


class Emulator:
    """The forwarder; an async context manager: sockets open inside, closed on exit.

    ``snapshot()`` is the network's state and counters at this moment (JSON-ready);
    ``snapshots(interval_s)`` yields one every ``interval_s`` wall seconds.
    """

    def __init__(self, config: NetemConfig, *, network: Network | None = None) -> None:
        self.config = config
        self.network = network or config.network()
        self._vehicle: list[_Side] = []
        self._gcs: list[_Side] = []
        self._start = time.monotonic()
        self.unsent = 0  # delivered by the radio but no peer to hand it to (yet)
        self.delivered_without_route = 0  # handed over while the vehicle had no route
        self._closed = asyncio.Event()
        self.participant: Participant | None = None
        self._virtual: LockstepLoop | None = None

    def now_s(self) -> float:
        """Simulated seconds since the emulator opened (in lockstep: the world's time)."""
        if self._virtual is not None:
            return self._virtual.time()
        return self.config.speedup * (time.monotonic() - self._start)

    @property
    def _speedup(self) -> float:
        return 1.0 if self._virtual is not None else self.config.speedup

    async def __aenter__(self) -> Self:
        await self.open()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:  # fmt: skip
        await self.close()

    async def open(self) -> None:
        """Bind every socket; in lockstep join the clock first and say ready last
        (OSError naming the port, LockstepError naming the clock)."""
        loop = asyncio.get_running_loop()
        cfg = self.config
        self._start = time.monotonic()
        try:
            if cfg.lockstep is not None:
                if not isinstance(loop, LockstepLoop):
                    raise RuntimeError("a lockstep emulator runs on a LockstepLoop")
                self.participant = Participant(loop, "netem", logger=log)
                await self.participant.connect(*cfg.lockstep)
                self._virtual = loop
            for k in range(1, cfg.count + 1):
                self._vehicle.append(await self._bind(loop, cfg.vehicles, k, self._from_vehicle(k)))
                self._gcs.append(await self._bind(loop, cfg.gcs, k, self._from_gcs(k)))
            if self.participant is not None:
                self.participant.ready()
        except BaseException:
            await self.close()
            raise

    async def _bind(
        self,
        loop: asyncio.AbstractEventLoop,
        side: Endpoint,
        k: int,
        on_packet: Callable[[bytes], None],
    ) -> _Side:
        port = side.port + k - 1
        listen = side.mode is EndpointMode.UDPIN
        local = (side.host, port) if listen else ("0.0.0.0", 0)
        peer = None if listen else (side.host, port)
        try:
            _, proto = await open_udp(lambda: _Side(on_packet, peer), local_addr=local)
        except OSError as exc:
            raise OSError(exc.errno, f"cannot bind UDP {local[0]}:{local[1]}: "
                          f"{exc.strerror or exc}") from None  # fmt: skip
        return proto

    async def close(self) -> None:
        for side in (*self._vehicle, *self._gcs):
            if side.transport is not None:
                side.transport.close()
        self._vehicle.clear()
        self._gcs.clear()
        if self.participant is not None:
            self.participant.close()
        self._closed.set()

    def _from_vehicle(self, k: int) -> Callable[[bytes], None]:
        def on_packet(data: bytes) -> None:
            now = self.now_s()
            self.network.observe(k, data, now)
            self._forward(k, Direction.UP, data, now)

        return on_packet

    def _from_gcs(self, k: int) -> Callable[[bytes], None]:
        def on_packet(data: bytes) -> None:
            self._forward(k, Direction.DOWN, data, self.now_s())

        return on_packet

    def _forward(self, k: int, direction: Direction, data: bytes, now_s: float) -> None:
        verdict = self.network.verdict(k, direction, len(data), now_s)
        if verdict.outcome is not Outcome.DELIVERED:
            return
        out = (self._gcs if direction is Direction.UP else self._vehicle)[k - 1]
        delay = verdict.delay_s / self._speedup
        if delay <= 0.0:
            self._hand(k, direction, out, data, checked=True)
        else:
            loop = asyncio.get_running_loop()
            loop.call_later(delay, self._hand, k, direction, out, data)

    def _hand(
        self, k: int, direction: Direction, out: _Side, data: bytes, *, checked: bool = False
    ) -> None:
        now = self.now_s()
        if not checked and not self.network.has_route(k, now):
            self.network.revoke(k, direction, len(data), now)  # the route broke in flight
            return
        if not out.send(data):
            self.unsent += 1
        elif not self.network.has_route(k, now):
            self.delivered_without_route += 1

    def snapshot(self) -> dict[str, Any]:
        # in lockstep a look from outside comes at any moment: it must not recompute the graph
        snap = self.network.snapshot(self.now_s(), refresh=self._virtual is None)
        snap["speedup"] = self._speedup
        snap["unsent"] = self.unsent
        snap["delivered_without_route"] = self.delivered_without_route
        return snap

    async def snapshots(self, interval_s: float) -> AsyncIterator[dict[str, Any]]:
        """A snapshot every ``interval_s`` wall seconds, until the emulator closes."""
        while not self._closed.is_set():
            yield self.snapshot()
            try:
                await asyncio.wait_for(self._closed.wait(), interval_s)
            except TimeoutError:
                continue
