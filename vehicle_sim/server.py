"""The fleet over UDP: the only module with sockets and clocks (asyncio).

One UDP socket per vehicle, as PX4 SITL instances have: vehicle ``i`` sends to
``target_host:(base_port + i - 1)`` (every vehicle to ``base_port`` with
``shared_port``, one endpoint carrying many system ids) and replies to whoever talks to
it (``--listen`` binds that port instead, for clients that connect out). The target's
name is resolved once, at start. One tick task steps every
vehicle: simulated time is ``speedup * (monotonic() - start)``, each vehicle advances
to it in steps of at most ``1 / sim_tick_hz`` simulated seconds, and the frames each
step produced leave bundled in datagrams of at most 1400 bytes, the way PX4 packs its
UDP link.

In lockstep (``FleetConfig.lockstep``) the fleet hosts the clock protocol
(``skyrelay.lockstep``): its loop's clock is the world's virtual one, its sockets are the
world's, and the tick task steps every vehicle once per tick of the shared clock.
"""

from __future__ import annotations

import asyncio
import functools
import ipaddress
import json
import logging
import math
import socket
import sys
import time
from dataclasses import replace
from typing import Any, cast

import numpy as np

from skyrelay.lockstep import ClockHost, LockstepLoop, Participant, call_later_wall, open_udp
from vehicle_sim import control
from vehicle_sim.control import VehicleHandle
from vehicle_sim.fleet import FleetConfig, World, build_world, make_vehicle
from vehicle_sim.world import may_touch_each_other, may_touch_obstacles, obstacle_hits, vehicle_hits

log = logging.getLogger(__name__)
MTU_BYTES = 1400
PEER_EXPIRY_S = 30.0  # wall seconds a replying peer keeps receiving after it falls silent
RESOLVE_WAIT_S = 15.0  # wall seconds a --host name may take to appear (a container starting)


class VehicleLink(asyncio.DatagramProtocol):
    """One vehicle's socket: inbound frames to its face, outbound bundles to its peers."""

    def __init__(self, fleet: Fleet, handle: VehicleHandle, target: tuple[str, int] | None):
        self.fleet = fleet
        self.v = handle
        self.target = target
        self.peers: dict[tuple[str, int], float] = {}
        self.transport: asyncio.DatagramTransport | None = None
        self.sent_frames = 0
        self.t_s = 0.0  # this vehicle's simulated time

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.v.silenced:
            return
        wall = self.fleet.wall_s()
        face = self.v.face
        replies = face.receive(data, self.fleet.sim_now(wall), wall)
        if face.believed or face.signing is None:
            # with a key, telemetry goes only to whoever proved it holds it
            self.peers[addr] = wall
        if replies:
            self.send(replies)

    def error_received(self, exc: Exception) -> None:
        log.debug("vehicle %d: socket error %s", self.v.ap.sysid, exc)

    def send(self, frames: list[bytes]) -> None:
        transport = self.transport
        if self.v.silenced or transport is None or transport.is_closing():
            return
        self.sent_frames += len(frames)
        chunks: list[bytes] = []
        buf = b""
        for f in frames:
            if len(buf) + len(f) > MTU_BYTES and buf:
                chunks.append(buf)
                buf = f
            else:
                buf += f
        if buf:
            chunks.append(buf)
        now = self.fleet.wall_s()
        dests = [a for a, seen in self.peers.items() if now - seen < PEER_EXPIRY_S]
        if self.target is not None and self.target not in dests:
            dests.append(self.target)
        for addr in dests:
            for chunk in chunks:
                transport.sendto(chunk, addr)


class ControlProtocol(asyncio.DatagramProtocol):
    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        replies = [control.handle(self.fleet.handles, line) for line in data.splitlines() if line]
        host = self.fleet.clock_host
        for reply in replies:
            if host is not None and "vehicles" in reply:
                reply["lockstep"] = host.status()
        if self.transport is not None:
            for reply in replies or [{"ok": False, "error": "empty request"}]:
                self.transport.sendto(json.dumps(reply).encode() + b"\n", addr)


class Fleet:
    """N vehicles, their sockets and the tick loop."""

    def __init__(self, cfg: FleetConfig, world: World | None = None) -> None:
        self._loop: LockstepLoop | None = None  # in lockstep: its clock is the world's
        self.cfg = cfg
        self.world = world or build_world(cfg)
        self.handles: dict[int, VehicleHandle] = {}
        lockstep = cfg.lockstep
        # SYSTEM_TIME's clock: UNIX time at simulated 0 (in lockstep the run's start time)
        boot_unix_s = time.time() if lockstep is None else lockstep.epoch_unix_s
        for sysid in range(1, cfg.count + 1):
            ap, face = make_vehicle(cfg, self.world, sysid, boot_unix_s=boot_unix_s,
                                    unix_clock=self.unix_now)  # fmt: skip
            self.handles[sysid] = VehicleHandle(ap, face)
        self.links: list[VehicleLink] = []
        self.t0_wall = time.monotonic()
        self.stop = asyncio.Event()
        self.contacts: set[tuple[str, int, int]] = set()
        self.rng = np.random.default_rng(cfg.seed)
        self._control: asyncio.DatagramTransport | None = None
        self.ticks = 0
        self.clock_host: ClockHost | None = None
        obstacles = self.world.obstacles
        half = 0.5 * self.world.vehicle_size_m
        pairs = zip(obstacles.centers_m, obstacles.radii_m, strict=True)
        self._circles = [(float(c[0]), float(c[1]), float(r) + half) for c, r in pairs]
        self.lost_reason: str | None = None  # why the lockstep world stopped under us

    def _clock_stopped(self, reason: str) -> None:
        self.lost_reason = reason
        self.stop.set()

    def unix_now(self) -> float:
        """UNIX time for signing: the wall clock, or the lockstep world's epoch + its time
        (the ground station's clocks, so that both ends judge a timestamp alike)."""
        if self._loop is None or self.cfg.lockstep is None:
            return time.time()
        return self.cfg.lockstep.epoch_unix_s + self._loop.time()

    def wall_s(self) -> float:
        """Seconds of the fleet's pacing clock: wall seconds, or virtual ones in lockstep."""
        return time.monotonic() if self._loop is None else self._loop.time()

    def sim_now(self, wall_s: float | None = None) -> float:
        if self._loop is not None:
            return self._loop.time()
        wall = time.monotonic() if wall_s is None else wall_s
        return self.cfg.speedup * (wall - self.t0_wall)

    async def open(self) -> None:
        """Bind every socket (raises OSError naming the port on failure); in lockstep,
        first serve the clock and join it, last say ready."""
        loop = asyncio.get_running_loop()
        cfg = self.cfg
        # resolved once: sendto with a host name would look it up for every datagram (and
        # on the wall clock: a name that appears later is waited for in wall seconds)
        address = None if cfg.listen else await resolve_ipv4(cfg.target_host, RESOLVE_WAIT_S)
        if cfg.lockstep is not None:
            if not isinstance(loop, LockstepLoop):
                raise RuntimeError("a lockstep fleet runs on a LockstepLoop")
            participant = Participant(loop, "fleet", logger=log)
            participant.on_lost = self._clock_stopped
            self.clock_host = ClockHost(loop, cfg.lockstep, participant, logger=log)
            await self.clock_host.start()
            await participant.join()
            self._loop = loop
        bind = cfg.bind_host or default_bind(address)
        for sysid, handle in self.handles.items():
            port = cfg.port_of(sysid)
            local = (bind, port) if cfg.listen else (bind, 0)
            target = None if address is None else (address, port)
            try:
                _, proto = await open_udp(
                    functools.partial(VehicleLink, self, handle, target), local_addr=local
                )
            except OSError as exc:
                await self.close()
                raise OSError(exc.errno, f"cannot bind UDP {local[0]}:{local[1]}: "
                              f"{exc.strerror}") from None  # fmt: skip
            assert isinstance(proto, VehicleLink)
            self.links.append(proto)
        if cfg.control_port is not None:
            try:
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: ControlProtocol(self), local_addr=("127.0.0.1", cfg.control_port)
                )
            except OSError as exc:
                await self.close()
                raise OSError(exc.errno, f"cannot bind control port 127.0.0.1:"
                              f"{cfg.control_port}: {exc.strerror}") from None  # fmt: skip
            self._control = transport
        self.t0_wall = time.monotonic()
        if self.clock_host is not None:
            self.clock_host.participant.ready()

    async def close(self) -> None:
        for link in self.links:
            if link.transport is not None:
                link.transport.close()
        self.links.clear()
        if self._control is not None:
            self._control.close()
            self._control = None
        if self.clock_host is not None:
            self.clock_host.close()
            self.clock_host.participant.close()
            self.clock_host = None

    def step_all(self, wall_s: float) -> None:
        """Advance every vehicle to now and send what it produced."""
        t_sim = self.sim_now(wall_s)
        max_dt = 1.0 / self.cfg.sim_tick_hz
        gust = self.cfg.gust_mps
        world = self.world
        check = len(world.obstacles) > 0 or len(self.links) > 1
        before = [(lk.v.ap.state.x_m, lk.v.ap.state.y_m, lk.v.ap.state.z_m) for lk in self.links
                  ] if check else None  # fmt: skip
        unix_s = self.unix_now()  # the signing clock, read once for the fleet's step
        for link in self.links:
            ap, face = link.v.ap, link.v.face
            span = t_sim - link.t_s
            if span <= 0:
                continue
            n = max(1, math.ceil(span / max_dt - 1e-9))
            dt = span / n
            frames: list[bytes] = []
            t = link.t_s
            for _ in range(n):
                t += dt
                if gust > 0:
                    ap.gust = (float(self.rng.normal(0, gust)), float(self.rng.normal(0, gust)))
                ap.step(dt, t)
                frames.extend(face.tick(t, wall_s, unix_s))
            link.t_s = t
            if frames:
                link.send(frames)
        if before is not None:
            self._collisions(before)
        self.ticks += 1

    def _collisions(self, before: list[tuple[float, float, float]]) -> None:
        flying = [i for i, lk in enumerate(self.links) if not lk.v.ap.state.on_ground
                  and not lk.v.ap.state.crashed]  # fmt: skip
        if not flying:
            self.contacts.clear()
            return
        world = self.world
        starts = [before[i] for i in flying]
        ends = [(s.x_m, s.y_m, s.z_m) for s in (self.links[i].v.ap.state for i in flying)]
        hits = []
        near = may_touch_obstacles(starts, ends, self._circles)
        if near:  # the exact test only for those within reach of an obstacle
            start, end = np.array([starts[i] for i in near]), np.array([ends[i] for i in near])
            for hit in obstacle_hits(start, end, world.obstacles, world.obstacle_ground_m,
                                     size_m=world.vehicle_size_m):  # fmt: skip
                hits.append(replace(hit, index=near[hit.index]))
        if len(flying) > 1 and may_touch_each_other(starts, ends, size_m=world.vehicle_size_m):
            hits += vehicle_hits(np.array(starts), np.array(ends), size_m=world.vehicle_size_m)
        now: set[tuple[str, int, int]] = set()
        for hit in hits:
            i = flying[hit.index]
            key = (hit.kind, i, hit.other if hit.kind == "obstacle" else flying[hit.other])
            now.add(key)
            if key in self.contacts:
                continue  # still touching: reported already
            if hit.kind == "obstacle":
                self.links[i].v.ap.collide(f"obstacle {hit.other}")
            else:
                j = key[2]
                self.links[i].v.ap.collide(f"vehicle {j + 1}")
                self.links[j].v.ap.collide(f"vehicle {i + 1}")
        self.contacts = now

    async def run(self) -> None:
        """Tick until ``stop`` is set (or --duration passes)."""
        cfg = self.cfg
        if cfg.lockstep is not None:
            await self._run_lockstep(cfg.lockstep.tick_s)
            return
        tick_hz = min(cfg.max_tick_hz, cfg.sim_tick_hz * cfg.speedup)
        period = 1.0 / max(tick_hz, 1.0)
        status = StatusPrinter(self) if _want_status(cfg) else None
        deadline = math.inf if cfg.duration_s is None else time.monotonic() + cfg.duration_s
        next_tick = time.monotonic()
        while not self.stop.is_set():
            wall = time.monotonic()
            if wall >= deadline:
                break
            self.step_all(wall)
            if status is not None:
                status.maybe_print(wall)
            next_tick += period
            delay = next_tick - time.monotonic()
            if delay < -period:  # fell behind (overloaded): do not try to catch up in a burst
                next_tick = time.monotonic()
                delay = 0.0
            await asyncio.sleep(delay if delay > 0 else 0)
        if status is not None:
            status.finish()

    async def _run_lockstep(self, tick_s: float) -> None:
        """One step of every vehicle per tick of the shared clock (the loop's, virtual)."""
        cfg = self.cfg
        loop = asyncio.get_running_loop()
        status = StatusPrinter(self) if _want_status(cfg) else None
        if cfg.duration_s is not None:
            call_later_wall(cfg.duration_s, self.stop.set)
        waiter: asyncio.Future[None] = loop.create_future()

        async def wake_on_stop() -> None:  # a frozen world has no next tick to wake us
            await self.stop.wait()
            if not waiter.done():
                waiter.set_result(None)

        watcher = asyncio.ensure_future(wake_on_stop())
        try:
            while not self.stop.is_set():
                self.step_all(self.wall_s())
                if status is not None:
                    status.maybe_print(time.monotonic())
                waiter = loop.create_future()
                loop.call_later(tick_s, _wake, waiter)
                await waiter
        finally:
            watcher.cancel()
            if status is not None:
                status.finish()


def _wake(waiter: asyncio.Future[None]) -> None:
    if not waiter.done():
        waiter.set_result(None)


async def resolve_ipv4(host: str, wait_s: float) -> str:
    """The IPv4 address of ``host``, retried for ``wait_s`` while the name does not resolve
    (a compose service's name appears once its container starts); OSError after that."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + wait_s
    while True:
        try:
            infos = await loop.getaddrinfo(host, None, family=socket.AF_INET,
                                           type=socket.SOCK_DGRAM)  # fmt: skip
            return str(infos[0][4][0])
        except (socket.gaierror, UnicodeError) as exc:
            if loop.time() >= deadline:
                reason = getattr(exc, "strerror", None) or str(exc)
                raise OSError(0, f"--host {host}: cannot resolve it: {reason}") from None
        await asyncio.sleep(0.25)


def default_bind(target: str | None) -> str:
    """Loopback when talking to this machine (or listening), every interface otherwise:
    a socket bound to 127.0.0.1 cannot reach another host."""
    if target is None or ipaddress.ip_address(target).is_loopback:
        return "127.0.0.1"
    return "0.0.0.0"


def _want_status(cfg: FleetConfig) -> bool:
    return sys.stderr.isatty() if cfg.status is None else cfg.status


class StatusPrinter:
    """A one-line status per vehicle on the terminal, redrawn once a second."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.next_s = 0.0
        self.lines = 0
        self.tty = sys.stderr.isatty()

    def maybe_print(self, wall_s: float) -> None:
        if wall_s < self.next_s:
            return
        self.next_s = wall_s + 1.0
        rows = [self.row(v) for v in self.fleet.handles.values()]
        out = sys.stderr
        if self.tty and self.lines:
            out.write(f"\x1b[{self.lines}F")
        for row in rows:
            out.write(row + ("\x1b[K\n" if self.tty else "\n"))
        out.flush()
        self.lines = len(rows)

    def row(self, v: VehicleHandle) -> str:
        ap = v.ap
        st = ap.state
        home_z = (ap.home or ap.origin)[2]
        flags = "".join(
            flag for flag, on in (("S", v.silenced), ("X", st.crashed),
                                  ("F", bool(ap.fs_memory.active))) if on
        )  # fmt: skip
        signing = v.face.signing
        refused = "" if signing is None else f" refused {sum(signing.rejected.values())}"
        return (
            f"sysid {ap.sysid:3d} {ap.flavour.mode_name(ap.mode):<12} "
            f"{'ARMED' if ap.armed else 'disarmed':<8} alt {st.z_m - home_z:7.1f} m "
            f"speed {math.hypot(st.vx_mps, st.vy_mps):5.1f} m/s "
            f"bat {100 * ap.battery_fraction():5.1f}% t {ap.now_s:8.1f} s{refused} {flags}"
        )

    def finish(self) -> None:
        sys.stderr.flush()


async def serve(cfg: FleetConfig, *, ready: Any = None) -> Fleet:
    """Open the fleet, run it until stopped, close it; returns the fleet for inspection."""
    fleet = Fleet(cfg)
    await fleet.open()
    if ready is not None:
        ready(fleet)
    try:
        await fleet.run()
    finally:
        await fleet.close()
    return fleet
