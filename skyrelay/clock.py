"""Mission time, one clock object per process, and the one check of ``--speedup``.

Everything a process schedules (control periods, heartbeat timeouts, stream intervals,
radio latencies) is in *simulated* seconds, the seconds the fleet's ``time_boot_ms``
counts. Two clocks provide them:

* :class:`ScaledClock` (``--realtime``, real vehicles): the monotonic clock scaled,
  ``now() = speedup * (monotonic() - start)``. Each process paces itself on the wall
  clock; asyncio's own timers run in wall seconds, so a simulated duration is divided by
  ``speedup`` before it is slept (``loop_s``).
* :class:`LoopClock` (lockstep, the default of ``skyrelay sil``): the event loop's own
  time, which :class:`skyrelay.lockstep.LockstepLoop` makes virtual. Its seconds are
  simulated seconds already (``speedup`` 1): every ``asyncio.sleep``, ``wait_for`` and
  ``call_later`` in the process runs on the virtual clock, advanced tick by tick by the
  clock protocol, whatever else the machine is doing.

``unix_time()`` is what logs carry (tlog records, SYSTEM_TIME): the wall clock in real
time, the run's start time plus simulated time in lockstep.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Protocol, runtime_checkable

MAX_SPEEDUP = 1000.0
AS_FAST_AS_POSSIBLE = "max"


def check_speedup(value: float, *, what: str = "speedup") -> float:
    """``value`` as a speedup (simulated seconds per wall second) or ValueError naming it."""
    if not (isinstance(value, int | float) and math.isfinite(value)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    if not 0 < value <= MAX_SPEEDUP:
        raise ValueError(f"{what} must be in (0, {MAX_SPEEDUP:g}], got {value:g}")
    return float(value)


def parse_speedup(text: str, *, allow_max: bool = True) -> float | None:
    """A ``--speedup`` value: a number in (0, 1000], or ``max`` (None: as fast as the
    CPU allows, lockstep only). ValueError with the reason otherwise."""
    word = text.strip().lower()
    if word == AS_FAST_AS_POSSIBLE:
        if not allow_max:
            raise ValueError("'max' needs the lockstep clock; give a number")
        return None
    try:
        value = float(word)
    except ValueError:
        raise ValueError(f"expected a number or 'max', got {text!r}") from None
    return check_speedup(value)


@runtime_checkable
class Clock(Protocol):
    @property
    def speedup(self) -> float:
        """Simulated seconds per second of the event loop's clock."""
        ...

    def now(self) -> float:
        """Simulated seconds since an arbitrary, fixed start."""
        ...

    def loop_s(self, sim_s: float) -> float:
        """A duration in simulated seconds as seconds of the event loop's clock (what
        ``asyncio`` timeouts are given): ``sim_s / speedup``, never negative."""
        ...

    async def sleep(self, duration_s: float) -> None:
        """Sleep ``duration_s`` simulated seconds (0 or less: just yield)."""
        ...

    async def sleep_until(self, time_s: float) -> None:
        """Sleep until ``now() >= time_s`` (at once if it already is)."""
        ...


class ScaledClock:
    """The monotonic clock, scaled: ``now() = speedup * (monotonic() - start)``."""

    def __init__(self, speedup: float = 1.0) -> None:
        self._speedup = check_speedup(speedup)
        self._start = time.monotonic()

    @property
    def speedup(self) -> float:
        return self._speedup

    def now(self) -> float:
        return self._speedup * (time.monotonic() - self._start)

    def loop_s(self, sim_s: float) -> float:
        """A duration in simulated seconds as seconds of the event loop (wall seconds)."""
        return max(0.0, sim_s) / self._speedup

    def unix_time(self) -> float:
        return time.time()

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s) / self._speedup)

    async def sleep_until(self, time_s: float) -> None:
        await self.sleep(time_s - self.now())


class LoopClock:
    """The running event loop's clock, in simulated seconds (``speedup`` 1).

    On a :class:`~skyrelay.lockstep.LockstepLoop` that has joined the clock protocol,
    ``now()`` is the shared virtual time; ``unix_time()`` maps it onto ``epoch_unix_s``,
    the run's start time, so that a tlog of a lockstep run reads like any other.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, *, epoch_unix_s: float = 0.0) -> None:
        self._loop = loop
        self.epoch_unix_s = epoch_unix_s

    @property
    def speedup(self) -> float:
        return 1.0

    def now(self) -> float:
        return self._loop.time()

    def loop_s(self, sim_s: float) -> float:
        return max(0.0, sim_s)

    def unix_time(self) -> float:
        return self.epoch_unix_s + self._loop.time()

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s))

    async def sleep_until(self, time_s: float) -> None:
        await asyncio.sleep(max(0.0, time_s - self._loop.time()))
