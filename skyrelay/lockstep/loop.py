"""An asyncio event loop whose clock is virtual while the process is in lockstep.

``LockstepLoop`` is a ``SelectorEventLoop`` with four changes, so that code written for
asyncio (``sleep``, ``wait_for``, ``call_later``, ``asyncio.timeout``, ``to_thread``)
runs on the shared virtual clock unchanged:

* ``time()`` is the virtual time set by :meth:`advance` between :meth:`enter_virtual`
  and :meth:`leave_virtual`, the wall (monotonic) clock before and after. Entering
  shifts every timer already scheduled by the same amount, so a sleep begun on the wall
  clock lasts as long on the virtual one; the virtual times themselves are exact tick
  multiples, identical from run to run.
* Timers that fall due at the same instant run in the order they were scheduled (a
  sequence number breaks the tie), whatever other timers came and went meanwhile.
* ``run_in_executor`` (and so ``asyncio.to_thread``) runs the function inline while the
  clock is virtual: a worker thread finishing at an unpredictable moment would be the
  one thing that made a tick's outcome depend on the machine.
* When the loop is about to block with nothing ready, it asks its ``idle`` hook first
  (the lockstep participant reports its tick finished there). Wall-clock timers
  (:meth:`call_at_wall`) keep working in both modes: the clock protocol's pacing and
  watchdogs run on them.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import os
import selectors
import time
from collections.abc import Callable, Coroutine, Mapping
from concurrent.futures import Executor
from typing import Any, TypeVar

T = TypeVar("T")
VIRTUAL_RESOLUTION_S = 1e-6  # a timer within this of a tick falls due at that tick


class _OrderedTimer(asyncio.TimerHandle):
    """A timer ordered by (when, order scheduled): ties run first come, first served."""

    __slots__ = ("_order", "_owner")

    def __init__(  # noqa: PLR0917 (asyncio.TimerHandle's own positional signature, plus one)
        self, when: float, callback: Callable[..., object], args: tuple[Any, ...],
        loop: asyncio.AbstractEventLoop, context: Any, order: int,
    ) -> None:  # fmt: skip
        super().__init__(when, callback, args, loop, context)
        self._order = order
        self._owner = loop

    def _key(self) -> tuple[float, int]:
        return (self.when(), self._order)

    def _run(self) -> None:
        loop = self._owner
        if isinstance(loop, LockstepLoop) and loop._virtual and self.when() > loop._vtime:
            # due within the resolution of this tick: its own time has come, so that code
            # waiting until it (``deadline - loop.time()``) finds nothing left to wait
            loop._vtime = self.when()
        super()._run()

    def __lt__(self, other: object) -> bool:
        if isinstance(other, _OrderedTimer):
            return self._key() < other._key()
        return super().__lt__(other)  # type: ignore[operator]  # typeshed: TimerHandle only

    def __le__(self, other: object) -> bool:
        if isinstance(other, _OrderedTimer):
            return self._key() <= other._key()
        return super().__le__(other)  # type: ignore[operator]  # typeshed: TimerHandle only

    def __gt__(self, other: object) -> bool:
        if isinstance(other, _OrderedTimer):
            return self._key() > other._key()
        return super().__gt__(other)  # type: ignore[operator]  # typeshed: TimerHandle only

    def __ge__(self, other: object) -> bool:
        if isinstance(other, _OrderedTimer):
            return self._key() >= other._key()
        return super().__ge__(other)  # type: ignore[operator]  # typeshed: TimerHandle only


class _HookedSelector(selectors.BaseSelector):
    """The loop's selector, asking the loop before it blocks and waking it for wall timers."""

    def __init__(self, inner: selectors.BaseSelector) -> None:
        self._inner = inner
        self.loop: LockstepLoop | None = None

    def register(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.register(fileobj, events, data)

    def unregister(self, fileobj: Any) -> selectors.SelectorKey:
        return self._inner.unregister(fileobj)

    def modify(self, fileobj: Any, events: int, data: Any = None) -> selectors.SelectorKey:
        return self._inner.modify(fileobj, events, data)

    def get_map(self) -> Mapping[Any, selectors.SelectorKey]:
        return self._inner.get_map()

    def close(self) -> None:
        self._inner.close()

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        loop = self.loop
        if loop is None:
            return self._inner.select(timeout)
        if loop._virtual and timeout is not None and timeout < VIRTUAL_RESOLUTION_S:
            # a timer within the resolution of now is due now (asyncio runs it at this
            # instant after the select): not idle, or its work would follow our report
            timeout = 0
        if (timeout is None or timeout > 0) and loop._on_idle():
            timeout = 0  # the hook made work ready: do not block
        wall = loop._wall_timeout()
        if wall is not None and (timeout is None or wall < timeout):
            timeout = wall
        if loop._virtual and timeout is not None and timeout > 0:
            # virtual timers fall due only when the clock protocol advances time, which
            # arrives as I/O: block until then (or a wall timer), not for their duration
            timeout = wall
        events = self._inner.select(timeout)
        loop._run_wall_timers()
        return events


class LockstepLoop(asyncio.SelectorEventLoop):
    """The event loop of a process that may join the lockstep clock (see module doc)."""

    def __init__(self) -> None:
        selector = _HookedSelector(selectors.DefaultSelector())
        super().__init__(selector)
        selector.loop = self
        self._virtual = False
        self._vtime = 0.0
        self._wall_base = 0.0  # time() = _wall_base + monotonic() off the virtual clock
        self._order = itertools.count()
        self._wall_timers: list[tuple[float, int, asyncio.Handle]] = []
        self.idle: Callable[[], bool] | None = None
        self.participant: Any = None  # the lockstep Participant living on this loop, if any

    # --- the clock ----------------------------------------------------------------------------
    def time(self) -> float:
        if self._virtual:
            return self._vtime
        return self._wall_base + time.monotonic()

    @property
    def virtual(self) -> bool:
        return self._virtual

    def enter_virtual(self, time_s: float) -> None:
        """From now on ``time()`` is ``time_s`` until :meth:`advance` moves it; timers
        already scheduled keep their remaining durations."""
        shift = time_s - self.time()
        for timer in self._scheduled:  # type: ignore[attr-defined]  # BaseEventLoop internal
            timer._when += shift
        self._vtime = time_s
        self._virtual = True
        self._clock_resolution = VIRTUAL_RESOLUTION_S

    def advance(self, time_s: float) -> None:
        """Set the virtual time (never backwards)."""
        if not self._virtual:
            raise RuntimeError("advance() before enter_virtual()")
        if time_s < self._vtime:
            raise ValueError(f"virtual time cannot go back from {self._vtime} to {time_s}")
        self._vtime = time_s

    def leave_virtual(self) -> None:
        """Back on the wall clock, continuing from the virtual time reached."""
        if self._virtual:
            self._wall_base = self._vtime - time.monotonic()
            self._virtual = False

    # --- timers -------------------------------------------------------------------------------
    def call_at(  # type: ignore[override]  # narrower than typeshed's
        self, when: float, callback: Callable[..., object], *args: Any, context: Any = None
    ) -> asyncio.TimerHandle:
        self._check_closed()  # type: ignore[attr-defined]  # BaseEventLoop internal
        timer = _OrderedTimer(when, callback, args, self, context, next(self._order))
        heapq.heappush(self._scheduled, timer)  # type: ignore[attr-defined]  # BaseEventLoop internal
        timer._scheduled = True  # type: ignore[attr-defined]  # BaseEventLoop internal
        return timer

    def call_at_wall(self, when_monotonic_s: float, callback: Callable[..., object],
                     *args: Any) -> asyncio.Handle:  # fmt: skip
        """``callback(*args)`` once ``time.monotonic()`` reaches ``when_monotonic_s``,
        virtual clock or not. Returns a handle that can be cancelled."""
        handle = asyncio.Handle(callback, args, self)
        heapq.heappush(self._wall_timers, (when_monotonic_s, next(self._order), handle))
        return handle

    def call_later_wall(self, delay_s: float, callback: Callable[..., object],
                        *args: Any) -> asyncio.Handle:  # fmt: skip
        return self.call_at_wall(time.monotonic() + delay_s, callback, *args)

    def _wall_timeout(self) -> float | None:
        while self._wall_timers and self._wall_timers[0][2].cancelled():
            heapq.heappop(self._wall_timers)
        if not self._wall_timers:
            return None
        return max(0.0, self._wall_timers[0][0] - time.monotonic())

    def _run_wall_timers(self) -> None:
        now = time.monotonic()
        while self._wall_timers and self._wall_timers[0][0] <= now:
            _, _, handle = heapq.heappop(self._wall_timers)
            if not handle.cancelled():
                self._ready.append(handle)  # type: ignore[attr-defined]  # BaseEventLoop internal

    def _on_idle(self) -> bool:
        hook = self.idle
        return bool(hook()) if hook is not None else False

    def io_ready(self) -> bool:
        """Is a file descriptor ready right now? A datagram sent over loopback is readable
        once ``sendto`` returns, unless the kernel deferred its delivery to a softirq
        thread: one yield of the CPU lets that land before time jumps past it."""
        inner = self._selector._inner  # type: ignore[attr-defined]  # BaseEventLoop internal
        if inner.select(0):
            return True
        os.sched_yield()
        return bool(inner.select(0))

    def jump_to_next_timer(self) -> bool:
        """Advance the virtual clock to the earliest timer (an idle hook for a process on
        its own: time jumps over what nobody waits through, as trio's autojump_clock does).
        False when no timer is pending."""
        scheduled = [t for t in self._scheduled if not t.cancelled()]  # type: ignore[attr-defined]  # BaseEventLoop internal
        if not scheduled:
            return False
        self.advance(max(self._vtime, min(t.when() for t in scheduled)))
        return True

    # --- worker threads -----------------------------------------------------------------------
    def run_in_executor(  # type: ignore[override]  # narrower than typeshed's
        self, executor: Executor | None, func: Callable[..., T], *args: Any
    ) -> asyncio.Future[T]:
        if not self._virtual:
            return super().run_in_executor(executor, func, *args)
        future: asyncio.Future[T] = self.create_future()
        try:
            future.set_result(func(*args))
        except (SystemExit, KeyboardInterrupt):
            raise
        except BaseException as exc:
            future.set_exception(exc)
        return future


async def wall_sleep(delay_s: float) -> None:
    """Sleep ``delay_s`` wall seconds on any loop (a LockstepLoop's virtual clock aside)."""
    loop = asyncio.get_running_loop()
    if not isinstance(loop, LockstepLoop):
        await asyncio.sleep(delay_s)
        return
    done = loop.create_future()
    handle = loop.call_later_wall(delay_s, _set_done, done)
    try:
        await done
    finally:
        handle.cancel()


def _set_done(future: asyncio.Future[None]) -> None:
    if not future.done():
        future.set_result(None)


def call_later_wall(delay_s: float, callback: Callable[..., object], *args: Any) -> Any:
    """``loop.call_later`` in wall seconds on any running loop; returns a cancellable handle."""
    loop = asyncio.get_running_loop()
    if isinstance(loop, LockstepLoop):
        return loop.call_later_wall(delay_s, callback, *args)
    return loop.call_later(delay_s, callback, *args)


def run_on_virtual_time(main: Coroutine[Any, Any, T], *, start_s: float = 0.0) -> T:
    """Run ``main`` on a LockstepLoop of its own whose virtual clock jumps from timer to
    timer whenever nothing else can run (no callback ready, no socket readable): seconds of
    timeouts and sleeps take no wall time, and the outcome does not depend on the machine
    (for tests of timing logic, loopback sockets between the parts included)."""

    async def virtual() -> T:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        loop.enter_virtual(start_s)
        loop.idle = lambda: loop.io_ready() or loop.jump_to_next_timer()
        return await main

    with asyncio.Runner(loop_factory=new_loop) as runner:
        return runner.run(virtual())


def new_loop() -> LockstepLoop:
    """A fresh LockstepLoop (for ``asyncio.Runner(loop_factory=...)``)."""
    return LockstepLoop()
