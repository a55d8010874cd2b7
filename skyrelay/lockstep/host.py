"""The coordinator served on a process's own loop: remote members over TCP, the host
process itself in-process, and the pacing of ticks on the wall clock.

With a ceiling (``--speedup S``) a tick starts no earlier than ``S`` times faster than the
wall clock allows, measured from an anchor; a world that falls more than
``CATCH_UP_S`` behind (a slow tick, a freeze while it waited for a member) is re-anchored
rather than let to race. Without a ceiling (``--speedup max``) the next tick starts the
moment the last member reports done.
"""

from __future__ import annotations

import asyncio
import logging
import time
from dataclasses import dataclass
from typing import Any, cast

from skyrelay.lockstep.coordinator import Coordinator, Message, ProtocolError
from skyrelay.lockstep.loop import LockstepLoop
from skyrelay.lockstep.participant import Participant, _Link
from skyrelay.lockstep.wire import LineReader, encode

log = logging.getLogger(__name__)
CATCH_UP_S = 0.5  # wall seconds behind the ceiling's schedule before it is re-anchored
LOCAL = 0  # the host's own member id


@dataclass(frozen=True, slots=True, kw_only=True)
class HostSettings:
    """The clock this process hosts (``skyrelay sim --lockstep-port``)."""

    port: int
    host: str = "127.0.0.1"
    size: int = 2  # members, the host included
    tick_s: float = 0.04
    ceiling: float | None = None  # at most this many simulated seconds per wall second
    epoch_unix_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ValueError(f"lockstep port must be 0..65535, got {self.port}")
        if not 1 <= self.size <= 64:
            raise ValueError(f"a lockstep world has 1..64 members, got {self.size}")
        if not 0.001 <= self.tick_s <= 1.0:
            raise ValueError(f"tick must be 1..1000 ms, got {self.tick_s * 1000:g} ms")


class _MemberConnection(asyncio.Protocol):
    def __init__(self, host: ClockHost) -> None:
        self.host = host
        self.pid = 0
        self.transport: asyncio.Transport | None = None
        self._reader = LineReader()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)
        self.pid = self.host._connected(self)

    def data_received(self, data: bytes) -> None:
        try:
            messages = self._reader.feed(data)
        except ValueError as exc:
            self.host._refuse(self.pid, str(exc))
            return
        for msg in messages:
            self.host._message(self.pid, msg)

    def connection_lost(self, exc: Exception | None) -> None:
        self.host._disconnected(self.pid, str(exc) if exc else "connection closed")

    def send(self, msg: Message) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.write(encode(msg))

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class _LocalLink(_Link):
    def __init__(self, host: ClockHost) -> None:
        self.host = host

    def send(self, msg: Message) -> bool:
        self.host.loop.call_soon(self.host._message, LOCAL, msg)
        return True


class ClockHost:
    """Serve the clock on ``settings.host:port``; ``participant`` is this process's member."""

    def __init__(self, loop: LockstepLoop, settings: HostSettings, participant: Participant,
                 *, logger: logging.Logger | None = None) -> None:  # fmt: skip
        self.loop = loop
        self.settings = settings
        self.log = logger or log
        self.coordinator = Coordinator(
            settings.tick_s, settings.size, epoch_unix_s=settings.epoch_unix_s, log=self.log
        )
        self.participant = participant
        self._conns: dict[int, _MemberConnection] = {}
        self._next_pid = 1
        self._server: asyncio.Server | None = None
        self._wake: asyncio.Handle | None = None
        self._anchor: tuple[float, float] | None = None  # (wall, simulated) of the schedule
        self.started_wall: float | None = None
        self.last_wall = 0.0  # when the last tick started
        self.ticks = 0
        self._closing = False
        self.coordinator.connect(LOCAL)
        participant.attach(_LocalLink(self))

    @property
    def port(self) -> int:
        if self._server is None or not self._server.sockets:
            return self.settings.port
        return int(self._server.sockets[0].getsockname()[1])

    async def start(self) -> None:
        """Listen (OSError naming the port when it cannot be bound)."""
        s = self.settings
        try:
            self._server = await self.loop.create_server(
                lambda: _MemberConnection(self), s.host, s.port
            )
        except OSError as exc:
            raise OSError(exc.errno, f"cannot listen for the lockstep clock on {s.host}:"
                          f"{s.port}: {exc.strerror or exc}") from None  # fmt: skip

    def close(self) -> None:
        self._closing = True
        if self._wake is not None:
            self._wake.cancel()
        for conn in list(self._conns.values()):
            conn.send({"op": "stop", "reason": "the clock's host is shutting down"})
            conn.close()
        if self._server is not None:
            self._server.close()
            self._server = None

    def status(self) -> dict[str, Any]:
        """Where the world is; ``wall_s`` is the wall time from its first tick to its
        last, ``speedup`` simulated seconds per wall second over it."""
        c = self.coordinator
        wall = 0.0 if self.started_wall is None else self.last_wall - self.started_wall
        return {
            "tick": c.k, "time_s": round(c.time_s(), 6), "tick_s": c.tick_s,
            "members": sorted(m.name for m in c.members.values() if m.in_world),
            "waiting_for": c.size - len([m for m in c.members.values() if m.ready]),
            "ceiling": self.settings.ceiling, "port": self.port, "wall_s": round(wall, 3),
            "speedup": round(c.time_s() / wall, 2) if wall > 0 else None,
            "stopped": c.stopped,
        }  # fmt: skip

    # --- members ------------------------------------------------------------------------------
    def _connected(self, conn: _MemberConnection) -> int:
        pid = self._next_pid
        self._next_pid += 1
        self._conns[pid] = conn
        self.coordinator.connect(pid)
        return pid

    def _disconnected(self, pid: int, reason: str) -> None:
        self._conns.pop(pid, None)
        if self._closing:
            return
        self.coordinator.disconnect(pid, reason)
        self._pump()

    def _refuse(self, pid: int, reason: str) -> None:
        self.log.warning("lockstep: %s", reason)
        conn = self._conns.get(pid)
        if conn is not None:
            conn.send({"op": "error", "reason": reason})
            conn.close()
        elif pid == LOCAL:
            self.loop.call_soon(self.participant._on_message, {"op": "error", "reason": reason})

    def _message(self, pid: int, msg: Message) -> None:
        try:
            self.coordinator.message(pid, msg)
        except ProtocolError as exc:
            self._refuse(pid, str(exc))
            self.coordinator.disconnect(pid, str(exc))
        self._pump()

    # --- ticks --------------------------------------------------------------------------------
    def _pump(self) -> None:
        c = self.coordinator
        for notice in c.notices:
            self.log.warning("lockstep: %s", notice)
        c.notices.clear()
        self._flush()
        if c.can_start():
            self._try_start()
        elif not c.running:
            self._anchor = None  # frozen: the schedule starts afresh when the world is whole

    def _flush(self) -> None:
        for pid, msg in self.coordinator.take_outbox():
            if pid == LOCAL:
                self.loop.call_soon(self.participant._on_message, msg)
            elif (conn := self._conns.get(pid)) is not None:
                conn.send(msg)

    def _try_start(self) -> None:
        if self._wake is not None:
            self._wake.cancel()
            self._wake = None
        c = self.coordinator
        if not c.can_start():
            return
        ceiling = self.settings.ceiling
        now = time.monotonic()
        if ceiling is not None:
            t_next = (c.k + 1) * c.tick_s
            if self._anchor is None:
                self._anchor = (now, t_next)
            due = self._anchor[0] + (t_next - self._anchor[1]) / ceiling
            if now < due:
                if self._wake is None:
                    self._wake = self.loop.call_at_wall(due, self._try_start)
                return
            if now - due > CATCH_UP_S:
                self._anchor = (now, t_next)
        if self.started_wall is None:
            self.started_wall = now
        self.last_wall = now
        c.start_tick()
        self.ticks += 1
        self._flush()
