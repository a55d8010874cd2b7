"""SystemChannel: everything one endpoint knows about one system id, and its subscriptions.

The ``MavlinkConnection`` routes each accepted message by source system id to the
system's channel: its ``TelemetryTracker`` (the latest state, woken waiters) and the
``Subscription``s the links have armed for the answers they expect.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

from ground_station.links.codec import SequenceTracker, SeqVerdict
from ground_station.links.tracker import TelemetryTracker
from ground_station.links.types import LinkStats, Telemetry

Message = Any  # pymavlink MAVLink_message
Address = tuple[str, int]


class Subscription:
    """Messages of some types from one system that pass ``predicate``, queued for a waiter.

    Armed (registered) before the request is sent, so that an answer arriving at once is
    never missed (STYLE seam 5, "expect before send").
    """

    def __init__(
        self, types: frozenset[str], predicate: Callable[[Message], bool], maxsize: int = 256
    ) -> None:
        self.types = types
        self.predicate = predicate
        self._queue: deque[Message] = deque(maxlen=maxsize)
        self._wakeup = asyncio.Event()

    def offer(self, msg: Message) -> None:
        if msg.get_type() in self.types and self.predicate(msg):
            self._queue.append(msg)
            self._wakeup.set()

    async def get(self, deadline: float) -> Message | None:
        """The next matching message, or None once the loop time passes ``deadline``."""
        loop = asyncio.get_running_loop()
        while not self._queue:
            remaining = deadline - loop.time()
            if remaining <= 0:
                return None
            self._wakeup.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._wakeup.wait(), remaining)
        return self._queue.popleft()


class SystemChannel:
    """Everything the endpoint knows about one system id."""

    def __init__(self, sysid: int, clock: Callable[[], float]) -> None:
        self.sysid = sysid
        self.address: Address | None = None
        self.tracker = TelemetryTracker(sysid, clock)
        self._seq: dict[int, SequenceTracker] = {}
        self.received = self.lost = self.duplicates = self.late = 0
        self._subscriptions: list[Subscription] = []
        self._changed = asyncio.Event()
        self.heartbeat_seen = asyncio.Event()
        self.became_vehicle = False

    @property
    def stats(self) -> LinkStats:
        return LinkStats(self.received, self.lost, self.duplicates, self.late)

    def snapshot(self) -> Telemetry:
        return self.tracker.snapshot(self.stats)

    def check(self, compid: int, seq: int, crc: int) -> SeqVerdict:
        tracker = self._seq.get(compid)
        if tracker is None:
            tracker = self._seq[compid] = SequenceTracker()
        verdict = tracker.check(seq, crc)
        self.lost += verdict.lost
        if verdict.accept:
            self.received += 1
        elif verdict.late:
            self.received += 1
            self.late += 1
        else:
            self.duplicates += 1
        return verdict

    def dispatch(self, msg: Message, *, late: bool = False) -> None:
        for sub in tuple(self._subscriptions):
            sub.offer(msg)
        was_vehicle = self.tracker.is_vehicle
        if self.tracker.update(msg, late=late):
            if msg.get_type() == "HEARTBEAT" and self.tracker.is_vehicle:
                self.heartbeat_seen.set()
                self.heartbeat_seen = asyncio.Event()
            # Wake every telemetry() waiter; each takes the latest snapshot (conflation).
            self._changed.set()
            self._changed = asyncio.Event()
        self.became_vehicle = not was_vehicle and self.tracker.is_vehicle

    async def changed(self) -> None:
        await self._changed.wait()

    @contextlib.contextmanager
    def subscribe(
        self, types: set[str] | frozenset[str], predicate: Callable[[Message], bool]
    ) -> Iterator[Subscription]:
        sub = Subscription(frozenset(types), predicate)
        self._subscriptions.append(sub)
        try:
            yield sub
        finally:
            self._subscriptions.remove(sub)
