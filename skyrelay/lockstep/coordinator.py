"""The clock protocol's coordinator, sans-I/O: who is in, which tick, what each must read.

Time advances in ticks of ``tick_s`` simulated seconds, ``t_k = k * tick_s``, and only
while the world holds exactly ``size`` ready members (fleet, emulator, ground station).
A tick goes:

1. The coordinator sends every member ``tick k`` with, for each (sender port, receiver
   port) pair ending at one of the member's MAVLink ports, the number of datagrams sent
   on that pair so far (``exp``).
2. The member reads until it holds that many, hands them to its sockets' handlers in a
   canonical order (by receiving port, then sending port, by each port's rank: the
   member's name and the port's place in its own list, never the port number, which
   changes from run to run), sets its clock to ``t_k``, runs what falls due, and reports
   ``done k`` with the datagrams it sent during the tick, per pair.
3. When every member is done, tick ``k + 1`` may start.

So a datagram sent during tick k is handled at the start of tick k + 1, by then certainly
received: nothing is in flight across a tick boundary, and no outcome depends on how
fast a process or the kernel was. The one-tick transport latency is the same in every
run (a co-simulation master's Jacobi scheme: each member steps on the others' outputs of
the previous communication point).

A member joins with ``hello`` (name), gets ``welcome`` (tick length, the current tick,
the run's epoch), opens its sockets, then says ``ready`` with its ports; it takes part
from the next tick. ``bye`` leaves after the current tick (answered ``left``), and a world
short of members is frozen until one joins again. A ready member whose connection closes
without ``bye`` (killed) stops the world: every other member is told ``stop``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

PROTOCOL_VERSION = 1
Pair = tuple[int, int]  # (sending port, receiving port)
Message = dict[str, Any]


class ProtocolError(Exception):
    """A member broke the clock protocol (the message says how)."""


@dataclass(slots=True)
class Member:
    pid: int
    name: str
    ports: tuple[int, ...] = ()
    ready: bool = False  # has said ready: in the world from the next tick
    in_world: bool = False  # takes part in ticks
    done_k: int = -1
    leaving: bool = False
    told_roster: int = -1  # roster version this member last heard


@dataclass(slots=True)
class Coordinator:
    tick_s: float
    size: int  # members needed for time to run
    epoch_unix_s: float = 0.0
    log: logging.Logger = field(default_factory=lambda: logging.getLogger(__name__))
    k: int = -1  # the last tick started
    running: bool = False  # tick k started and not every member is done
    members: dict[int, Member] = field(default_factory=dict)
    sent: dict[Pair, int] = field(default_factory=dict)
    told: dict[Pair, int] = field(default_factory=dict)
    owner: dict[int, int] = field(default_factory=dict)  # port -> pid
    roster_version: int = 0
    outbox: list[tuple[int, Message]] = field(default_factory=list)
    notices: list[str] = field(default_factory=list)  # for the host's log and status
    stopped: str | None = None  # why the world ended (a member vanished mid-run)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tick_s) and 0 < self.tick_s <= 1.0):
            raise ValueError(f"tick must be in (0, 1] s, got {self.tick_s}")
        if not 1 <= self.size <= 64:
            raise ValueError(f"a lockstep world has 1..64 members, got {self.size}")

    # --- inputs -------------------------------------------------------------------------------
    def connect(self, pid: int) -> None:
        self.members[pid] = Member(pid, name="?")

    def message(self, pid: int, msg: Message) -> None:
        """One message from member ``pid``; ProtocolError when it makes no sense."""
        member = self.members.get(pid)
        if member is None:
            raise ProtocolError(f"message from unknown member {pid}")
        op = msg.get("op")
        if op == "hello":
            self._hello(member, msg)
        elif op == "ready":
            self._ready(member, msg)
        elif op == "done":
            self._done(member, msg)
        elif op == "bye":
            member.leaving = True
            if not member.in_world:
                self._remove(member, "left")
                self.outbox.append((pid, {"op": "left", "k": self.k}))
            self._maybe_finish()
        else:
            raise ProtocolError(f"{member.name}: unknown op {op!r}")

    def disconnect(self, pid: int, reason: str) -> None:
        """Member ``pid``'s connection is gone: out of the world at once."""
        member = self.members.get(pid)
        if member is None:
            return
        vanished = not member.leaving and member.ready
        self._remove(member, reason)
        if vanished and self.stopped is None:
            # a member that dies mid-run takes the world with it: without it nothing that
            # follows is the same run (a member that says bye first leaves it frozen)
            self.stopped = f"{member.name} left the lockstep without saying bye ({reason})"
            self.notices.append(self.stopped)
            self.running = False
            for other in self.members.values():
                self.outbox.append((other.pid, {"op": "stop", "reason": self.stopped}))
            return
        self._maybe_finish()

    # --- ticks --------------------------------------------------------------------------------
    def world(self) -> list[Member]:
        return [m for m in self.members.values() if m.in_world]

    def can_start(self) -> bool:
        """True when the next tick may start (every member done, the world complete)."""
        if self.running or self.stopped is not None:
            return False
        world = [m for m in self.members.values() if m.ready]
        return len(world) == self.size

    def start_tick(self) -> None:
        if not self.can_start():
            raise RuntimeError("start_tick() while the world cannot run")
        self.k += 1
        joined = False
        for m in self.members.values():
            if m.ready and not m.in_world:
                m.in_world = True
                joined = True
        if joined:
            self.roster_version += 1
        roster = self._roster() if joined else None
        by_port: dict[int, list[Pair]] = {}
        for pair, n in self.sent.items():
            if self.told.get(pair) != n:
                by_port.setdefault(pair[1], []).append(pair)
        for m in self.world():
            exp = []
            for port in m.ports:
                for pair in by_port.get(port, ()):
                    n = self.sent[pair]
                    exp.append([pair[0], pair[1], n])
                    self.told[pair] = n
            msg: Message = {"op": "tick", "k": self.k, "exp": exp}
            if m.told_roster != self.roster_version:
                msg["roster"] = roster if roster is not None else self._roster()
                m.told_roster = self.roster_version
            self.outbox.append((m.pid, msg))
        self.running = True

    def take_outbox(self) -> list[tuple[int, Message]]:
        out, self.outbox = self.outbox, []
        return out

    def time_s(self, k: int | None = None) -> float:
        """Simulated time of tick ``k`` (default: the last started)."""
        k = self.k if k is None else k
        return max(k, 0) * self.tick_s

    # --- internals ----------------------------------------------------------------------------
    def _hello(self, member: Member, msg: Message) -> None:
        if msg.get("proto") != PROTOCOL_VERSION:
            raise ProtocolError(
                f"clock protocol version {msg.get('proto')!r}, this host speaks {PROTOCOL_VERSION}"
            )
        if self.stopped is not None:
            raise ProtocolError(f"the lockstep world has stopped: {self.stopped}")
        name = str(msg.get("name") or "member")
        taken = {m.name for m in self.members.values() if m is not member}
        member.name = name if name not in taken else f"{name}#{member.pid}"
        if len([m for m in self.members.values() if m.ready]) >= self.size:
            raise ProtocolError(f"the lockstep world is complete ({self.size} members); "
                                f"{member.name} cannot join")  # fmt: skip
        self.outbox.append((member.pid, {
            "op": "welcome", "tick_s": self.tick_s, "k": self.k, "epoch": self.epoch_unix_s,
            "name": member.name,
        }))  # fmt: skip

    def _ready(self, member: Member, msg: Message) -> None:
        ports = msg.get("ports")
        if not isinstance(ports, list) or not all(
            isinstance(p, int) and 0 < p < 65536 for p in ports
        ):
            raise ProtocolError(f"{member.name}: ready needs a list of UDP ports, got {ports!r}")
        if len(set(ports)) != len(ports):
            raise ProtocolError(f"{member.name}: a port twice in {ports}")
        for port in ports:
            other = self.owner.get(port)
            if other is not None and other != member.pid:
                raise ProtocolError(
                    f"{member.name}: port {port} belongs to {self.members[other].name}"
                )
        if len([m for m in self.members.values() if m.ready]) >= self.size:
            raise ProtocolError(f"the lockstep world is complete ({self.size} members)")
        member.ports = tuple(ports)
        member.ready = True
        for port in ports:
            self.owner[port] = member.pid
            self._drop_pairs_to(port)

    def _done(self, member: Member, msg: Message) -> None:
        k = msg.get("k")
        if not member.in_world:
            raise ProtocolError(f"{member.name}: done before its first tick")
        if k != self.k or member.done_k == self.k:
            raise ProtocolError(f"{member.name}: done {k!r} during tick {self.k}")
        mine = set(member.ports)
        for item in msg.get("sent", ()):
            src, dst, n = (int(v) for v in item)
            if src not in mine:
                raise ProtocolError(f"{member.name}: sent from port {src}, not one of its own")
            if dst in self.owner and n > 0:
                self.sent[(src, dst)] = self.sent.get((src, dst), 0) + n
        member.done_k = self.k
        self._maybe_finish()

    def _maybe_finish(self) -> None:
        if not self.running:
            return
        if any(m.done_k != self.k for m in self.world()):
            return
        self.running = False
        for m in [m for m in self.members.values() if m.leaving]:
            self._remove(m, "left")
            self.outbox.append((m.pid, {"op": "left", "k": self.k}))

    def _remove(self, member: Member, reason: str) -> None:
        self.members.pop(member.pid, None)
        for port in member.ports:
            if self.owner.get(port) == member.pid:
                del self.owner[port]
            self._drop_pairs_to(port)
        if member.in_world:
            self.roster_version += 1
            self.log.info("lockstep: %s out of the world at tick %d (%s)", member.name, self.k,
                          reason)  # fmt: skip

    def _drop_pairs_to(self, port: int) -> None:
        for pair in [p for p in self.sent if p[1] == port]:
            self.sent.pop(pair, None)
            self.told.pop(pair, None)

    def _roster(self) -> list[list[Any]]:
        rows: list[list[Any]] = []
        for m in self.world():
            rows.extend([port, m.name, i] for i, port in enumerate(m.ports))
        return rows


def ranks(roster: Iterable[list[Any]]) -> dict[int, tuple[str, int]]:
    """Port -> its canonical rank (member name, place in the member's list)."""
    return {int(port): (str(name), int(index)) for port, name, index in roster}
