"""Mission time: simulated seconds that run ``speedup`` times faster than the wall clock.

Everything the executor schedules (the control period, heartbeat timeouts, path samples,
pauses) is in simulated seconds, the same seconds the fleet's ``time_boot_ms`` counts
when ``skyrelay sim`` runs with the same ``--speedup``: both sides compute
``speedup * (monotonic() - start)``, so their clocks advance together and only their
starting points differ. Real vehicles are ``speedup = 1``.

Tests inject :class:`Clock` implementations of their own (a virtual clock that jumps
forward on every sleep).
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    @property
    def speedup(self) -> float:
        """Simulated seconds per wall second."""
        ...

    def now(self) -> float:
        """Simulated seconds since an arbitrary, fixed start."""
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
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        self._speedup = float(speedup)
        self._start = time.monotonic()

    @property
    def speedup(self) -> float:
        return self._speedup

    def now(self) -> float:
        return self._speedup * (time.monotonic() - self._start)

    def wall_s(self, sim_s: float) -> float:
        """A duration in simulated seconds as wall seconds."""
        return sim_s / self._speedup

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s) / self._speedup)

    async def sleep_until(self, time_s: float) -> None:
        await self.sleep(time_s - self.now())
