"""This process's side of the clock protocol: its MAVLink sockets, counted and held back.

A process joins with :meth:`Participant.join` (``welcome``: the loop's clock becomes the
virtual one, frozen), opens its MAVLink sockets with :func:`open_udp` (which routes them
through the participant), says :meth:`Participant.ready`, and from then on lives tick by
tick (see ``coordinator.py``):

* every datagram received on a managed socket waits in the inbox until the coordinator
  says it was sent in an earlier tick (``exp``); then, at the start of the tick, the
  inbox hands it to the socket's protocol, in a canonical order;
* every datagram sent is counted per (our port, their port) and reported with ``done``
  once the loop has nothing left to do at this instant (the loop's idle hook), so the
  coordinator can tell each receiver how many to wait for;
* nothing is sent before the first tick (held, then sent at its start), so that no
  datagram can reach a member before the member is counted.

Datagrams from outside the world (a port no member owns: a tool on the side, a stray
packet) are handed over at the start of the next tick, after the world's own.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import Any, TypeVar, cast

from skyrelay.errors import RuntimeFaultError
from skyrelay.lockstep.coordinator import PROTOCOL_VERSION, Message, Pair, ranks
from skyrelay.lockstep.loop import LockstepLoop, wall_sleep
from skyrelay.lockstep.wire import LineReader, encode

log = logging.getLogger(__name__)
GATHER_WARN_S = 2.0  # wall seconds a tick waits for datagrams the senders reported
RECV_BUFFER_BYTES = 1 << 20
Address = tuple[str, int]
_P = TypeVar("_P", bound=asyncio.DatagramProtocol)


class LockstepError(RuntimeFaultError):
    """The clock protocol failed (the coordinator refused us, or went away)."""


class _Link:
    """How a participant talks to its coordinator (over TCP, or in-process on the host)."""

    def send(self, msg: Message) -> bool:
        """Send ``msg``; True when it made work ready on this loop (in-process)."""
        raise NotImplementedError

    def close(self) -> None:
        pass


class TcpLink(asyncio.Protocol, _Link):
    """Newline-delimited JSON over one TCP connection (asyncio sets TCP_NODELAY)."""

    def __init__(self, participant: Participant) -> None:
        self.participant = participant
        self.transport: asyncio.Transport | None = None
        self._reader = LineReader()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.Transport, transport)

    def data_received(self, data: bytes) -> None:
        try:
            messages = self._reader.feed(data)
        except ValueError as exc:
            self.participant._lost(f"the clock sent garbage: {exc}")
            return
        for msg in messages:
            self.participant._on_message(msg)

    def connection_lost(self, exc: Exception | None) -> None:
        self.participant._lost("the connection to the clock closed" +
                               (f" ({exc})" if exc else ""))  # fmt: skip

    def send(self, msg: Message) -> bool:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.write(encode(msg))
        return False

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class Participant:
    """One process in the lockstep world (see module doc); lives on a LockstepLoop."""

    def __init__(self, loop: LockstepLoop, name: str, *,
                 logger: logging.Logger | None = None) -> None:  # fmt: skip
        self.loop = loop
        self.name = name
        self.log = logger or log
        self.state = "new"  # new, joined, ready, gathering, running, waiting, left, lost
        self.tick_s = 0.0
        self.epoch_unix_s = 0.0
        self.k = -1
        self.ports: list[int] = []
        self.on_lost: Callable[[str], None] | None = None
        self.lost_reason: str | None = None
        self._link: _Link | None = None
        self._welcome: asyncio.Future[Message] | None = None
        self._left: asyncio.Future[None] | None = None
        self._leave_asked = False
        self._ranks: dict[int, tuple[str, int]] = {}
        self._own_rank: dict[int, int] = {}
        self._expected: dict[Pair, int] = {}
        self._delivered: dict[Pair, int] = {}
        self._inbox: dict[Pair, deque[tuple[int, Callable[[bytes, Address], None], bytes,
                                             Address]]] = {}  # fmt: skip
        self._arrivals = itertools.count()
        self._unreported: dict[Pair, int] = {}
        self._held: list[tuple[asyncio.DatagramTransport, bytes, Address | None, int]] = []
        self._watchdog: asyncio.Handle | None = None
        self.ticks = 0
        loop.idle = self._idle
        loop.participant = self

    # --- lifetime -----------------------------------------------------------------------------
    def attach(self, link: _Link) -> None:
        self._link = link

    async def connect(self, host: str, port: int, *, timeout_s: float = 30.0) -> None:
        """Join the coordinator at ``host:port`` over TCP, retrying while it is not there
        yet (a container starting) for ``timeout_s`` wall seconds; LockstepError after."""
        loop = self.loop
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                _, proto = await asyncio.wait_for(
                    loop.create_connection(lambda: TcpLink(self), host, port), 5.0
                )
                break
            except (OSError, TimeoutError) as exc:
                why = getattr(exc, "strerror", None) or str(exc) or "no answer"
                if time.monotonic() >= deadline:
                    where = f"{host}:{port}"
                    raise LockstepError(f"cannot reach the lockstep clock at {where} within "
                                        f"{timeout_s:g} s: {why}") from None  # fmt: skip
                await wall_sleep(0.1)
        self.attach(proto)
        await self.join(timeout_s=timeout_s)

    async def join(self, *, timeout_s: float = 10.0) -> None:
        """Say hello; on welcome the loop's clock becomes the world's (frozen until ticks)."""
        if self._link is None:
            raise RuntimeError("join() before attach() or connect()")
        self._welcome = self.loop.create_future()
        self._send({"op": "hello", "name": self.name, "proto": PROTOCOL_VERSION})
        try:
            msg = await asyncio.wait_for(self._welcome, timeout_s)
        except TimeoutError:
            raise LockstepError(f"the lockstep clock did not welcome {self.name} within "
                                f"{timeout_s:g} s") from None  # fmt: skip
        self.tick_s = float(msg["tick_s"])
        self.epoch_unix_s = float(msg["epoch"])
        self.k = int(msg["k"])
        self.name = str(msg.get("name", self.name))
        self.loop.enter_virtual(max(self.k, 0) * self.tick_s)
        self.state = "joined"

    def ready(self) -> None:
        """Our sockets are open: take part from the next tick."""
        if self.state != "joined":
            raise RuntimeError(f"ready() in state {self.state}")
        self.state = "ready"
        self._send({"op": "ready", "ports": list(self.ports)})

    async def leave(self, *, timeout_s: float = 30.0) -> None:
        """Leave the world after the current tick; the loop goes back to the wall clock."""
        if self.state in ("left", "lost", "new"):
            self.loop.leave_virtual()
            return
        self._left = self.loop.create_future()
        if self.state in ("running", "joined", "ready"):
            self._send({"op": "bye"})
        else:  # between ticks: at the start of the next one, so that we leave at a tick's end
            self._leave_asked = True
        # wall seconds: our virtual clock stops once we are out (or the world is frozen)
        pause = asyncio.ensure_future(wall_sleep(timeout_s))
        try:
            await asyncio.wait({self._left, pause}, return_when=asyncio.FIRST_COMPLETED)
            if not self._left.done():
                self.log.warning("lockstep: no answer to bye within %g s", timeout_s)
            elif not self._left.cancelled():
                self._left.exception()  # the clock was lost meanwhile: said by _lost already
        finally:
            pause.cancel()
            if self.state != "lost":
                self._finish("left")

    def close(self) -> None:
        """Out of the world now (bye first, so that the others stay and wait)."""
        if self.state not in ("left", "lost", "new"):
            self._send({"op": "bye"})
        self._finish(self.state if self.state in ("left", "lost") else "left")

    def _finish(self, state: str) -> None:
        self.state = state
        self.loop.leave_virtual()
        if self._watchdog is not None:
            self._watchdog.cancel()
            self._watchdog = None
        if self._link is not None:
            link, self._link = self._link, None
            link.close()
        self._flush_held()  # anything still held goes out on the wall clock
        # what came in the last tick is handed over now, in the order a tick would use
        for *_, deliver, data, addr in self._batch(everything=True):
            with contextlib.suppress(Exception):
                deliver(data, addr)
        self._inbox.clear()

    def _lost(self, reason: str) -> None:
        if self.state in ("left", "lost"):
            return
        self.lost_reason = reason
        self.log.error("lockstep: %s", reason)
        self._finish("lost")
        for fut in (self._welcome, self._left):
            if fut is not None and not fut.done():
                fut.set_exception(LockstepError(reason))
        if self.on_lost is not None:
            self.on_lost(reason)

    @property
    def pending(self) -> int:
        """Datagrams received and not yet handed over (they wait for the next tick)."""
        return sum(len(queue) for queue in self._inbox.values())

    # --- sockets ------------------------------------------------------------------------------
    def register(self, port: int) -> None:
        if self.state not in ("new", "joined"):
            raise LockstepError(f"{self.name}: socket on port {port} opened after ready()")
        self._own_rank[port] = len(self.ports)
        self.ports.append(port)

    def received(self, port: int, data: bytes, addr: Address,
                 deliver: Callable[[bytes, Address], None]) -> None:  # fmt: skip
        if self.state in ("left", "lost"):
            deliver(data, addr)
            return
        pair = (int(addr[1]), port)
        queue = self._inbox.get(pair)
        if queue is None:
            queue = self._inbox[pair] = deque()
        queue.append((next(self._arrivals), deliver, data, addr))
        if self.state == "gathering" and self._complete():
            self._begin()

    def sent(self, transport: asyncio.DatagramTransport, port: int, data: bytes,
             addr: Address | None) -> None:  # fmt: skip
        """Called for every datagram a managed socket sends (instead of sending it)."""
        if self.ticks == 0 and self.state not in ("left", "lost"):
            self._held.append((transport, data, addr, port))
            return
        self._out(transport, port, data, addr)

    def _out(self, transport: asyncio.DatagramTransport, port: int, data: bytes,
             addr: Address | None) -> None:  # fmt: skip
        dst = addr if addr is not None else transport.get_extra_info("peername")
        if dst is not None and self.state not in ("left", "lost"):
            pair = (port, int(dst[1]))
            self._unreported[pair] = self._unreported.get(pair, 0) + 1
        transport.sendto(data, addr)

    def _flush_held(self) -> None:
        held, self._held = self._held, []
        for transport, data, addr, port in held:
            if not transport.is_closing():
                self._out(transport, port, data, addr)

    # --- the protocol -------------------------------------------------------------------------
    def _send(self, msg: Message) -> bool:
        if self._link is None:
            return False
        return self._link.send(msg)

    def _on_message(self, msg: Message) -> None:
        op = msg.get("op")
        if op == "welcome":
            if self._welcome is not None and not self._welcome.done():
                self._welcome.set_result(msg)
        elif op == "tick":
            self._on_tick(msg)
        elif op == "left":
            if self._left is not None and not self._left.done():
                self._left.set_result(None)
        elif op == "stop":
            self._lost(str(msg.get("reason", "the clock stopped")))
        elif op == "error":
            self._lost(str(msg.get("reason", "refused by the clock")))

    def _on_tick(self, msg: Message) -> None:
        if self.state not in ("ready", "waiting"):
            self._lost(f"tick {msg.get('k')} while {self.state}")
            return
        self.k = int(msg["k"])
        if "roster" in msg:
            self._ranks = ranks(msg["roster"])
        for src, dst, n in msg.get("exp", ()):
            self._expected[(int(src), int(dst))] = int(n)
        if self._complete():
            self._begin()
            return
        self.state = "gathering"
        self._watchdog = self.loop.call_later_wall(GATHER_WARN_S, self._gather_overdue)

    def _wanted(self) -> dict[Pair, int]:
        return {
            pair: n - self._delivered.get(pair, 0)
            for pair, n in self._expected.items()
            if n > self._delivered.get(pair, 0)
        }

    def _complete(self) -> bool:
        inbox = self._inbox
        return all(len(inbox.get(pair, ())) >= n for pair, n in self._wanted().items())

    def _gather_overdue(self) -> None:
        self._watchdog = None
        if self.state != "gathering":
            return
        missing = {
            pair: n - len(self._inbox.get(pair, ()))
            for pair, n in self._wanted().items()
            if len(self._inbox.get(pair, ())) < n
        }
        self.log.warning("lockstep: tick %d: datagrams reported sent never arrived (port -> "
                         "port: missing) %s; going on without them", self.k,
                         {f"{s}->{d}": n for (s, d), n in missing.items()})  # fmt: skip
        for pair, n in missing.items():
            self._delivered[pair] = self._delivered.get(pair, 0) + n
        self._begin()

    def _begin(self) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
            self._watchdog = None
        self.state = "running"
        self.loop.advance(self.k * self.tick_s)
        if self._leave_asked:
            self._leave_asked = False
            self._send({"op": "bye"})
        first = self.ticks == 0
        self.ticks += 1
        if first:
            self._flush_held()
        self._deliver()

    def _rank(self, port: int) -> tuple[int, str, int]:
        rank = self._ranks.get(port)
        return (0, *rank) if rank is not None else (1, "", port)

    def _batch(self, *, everything: bool = False) -> list[tuple[Any, ...]]:
        """Take what is due from the inbox in the canonical order: the datagrams of the
        world by (receiving port, sender's rank, arrival on the pair), then those from
        outside it in the order they came; ``everything``: all that is held, as the world
        ends."""
        wanted = self._wanted()
        if everything:
            wanted = {pair: len(queue) for pair, queue in self._inbox.items()
                      if queue and (pair in self._expected or pair[0] in self._ranks)}  # fmt: skip
        counted = set(self._ranks)
        batch: list[tuple[Any, ...]] = []
        for pair, n in wanted.items():
            queue = self._inbox.get(pair)
            if not queue:
                continue
            take = min(n, len(queue))
            key = (self._own_rank.get(pair[1], 1 << 30), self._rank(pair[0]))
            for i in range(take):
                _, deliver, data, addr = queue.popleft()
                batch.append((0, key, i, deliver, data, addr))
            self._delivered[pair] = self._delivered.get(pair, 0) + take
        for pair, queue in self._inbox.items():
            if queue and pair[0] not in counted and pair not in self._expected:
                while queue:  # from outside the world: now, in the order they came
                    arrival, deliver, data, addr = queue.popleft()
                    batch.append((1, (), arrival, deliver, data, addr))
        batch.sort(key=lambda item: item[:3])
        return batch

    def _deliver(self) -> None:
        for *_, deliver, data, addr in self._batch():
            try:
                deliver(data, addr)
            except Exception as exc:
                self.loop.call_exception_handler({
                    "message": f"lockstep: a datagram handler failed ({type(exc).__name__})",
                    "exception": exc,
                })  # fmt: skip

    def _idle(self) -> bool:
        if self.state != "running":
            return False
        self.state = "waiting"
        sent = [[s, d, n] for (s, d), n in self._unreported.items()]
        self._unreported = {}
        return self._send({"op": "done", "k": self.k, "sent": sent})


class _ManagedProtocol(asyncio.DatagramProtocol):
    """Between asyncio and a socket's own protocol: inbound datagrams go to the inbox."""

    def __init__(self, participant: Participant, inner: asyncio.DatagramProtocol) -> None:
        self.participant = participant
        self.inner = inner
        self.port = 0
        self.managed: ManagedTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        real = cast(asyncio.DatagramTransport, transport)
        self.port = int(real.get_extra_info("sockname")[1])
        sock = real.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
        self.participant.register(self.port)
        self.managed = ManagedTransport(self.participant, real, self.port)
        self.inner.connection_made(self.managed)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self.participant.received(self.port, data, addr, self.inner.datagram_received)

    def error_received(self, exc: Exception) -> None:
        self.inner.error_received(exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self.inner.connection_lost(exc)


class ManagedTransport(asyncio.DatagramTransport):
    """A datagram transport whose ``sendto`` is counted (and held before the first tick)."""

    def __init__(self, participant: Participant, real: asyncio.DatagramTransport,
                 port: int) -> None:  # fmt: skip
        super().__init__()
        self._participant = participant
        self._real = real
        self.port = port

    def sendto(self, data: Any, addr: Any = None) -> None:
        self._participant.sent(self._real, self.port, bytes(data), addr)

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        return self._real.get_extra_info(name, default)

    def is_closing(self) -> bool:
        return self._real.is_closing()

    def close(self) -> None:
        self._real.close()

    def abort(self) -> None:
        self._real.abort()

    def get_write_buffer_size(self) -> int:
        return self._real.get_write_buffer_size()  # type: ignore[attr-defined]  # typeshed lacks it


async def open_udp(
    protocol_factory: Callable[[], _P], **kwargs: Any
) -> tuple[asyncio.DatagramTransport, _P]:
    """``loop.create_datagram_endpoint(protocol_factory, **kwargs)``, through the process's
    lockstep participant when it has one (a MAVLink socket of the lockstep world)."""
    loop = asyncio.get_running_loop()
    participant = loop.participant if isinstance(loop, LockstepLoop) else None
    if participant is None or participant.state in ("left", "lost"):
        transport, proto = await loop.create_datagram_endpoint(protocol_factory, **kwargs)
        return transport, proto
    inner = protocol_factory()
    _, managed = await loop.create_datagram_endpoint(
        lambda: _ManagedProtocol(participant, inner), **kwargs
    )
    assert isinstance(managed, _ManagedProtocol)
    assert managed.managed is not None
    return managed.managed, inner
