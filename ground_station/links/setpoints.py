"""SetpointStream: hold the latest setpoint of one vehicle and re-send it on a period.

Setpoints carry no acknowledgement, so repetition is what makes them robust: a lost
packet is replaced by the next copy one period later, and PX4's OFFBOARD sees the
steady stream it requires. A position setpoint is held until replaced or stopped. A
velocity setpoint is held for ``velocity_hold_s`` only, then replaced by zero velocity
(hover): a caller that stalls must not leave a vehicle flying off.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ground_station.links import messages

if TYPE_CHECKING:
    from ground_station.links.transport import MavlinkConnection

Builder = Callable[[int], Any]  # time_boot_ms -> a pymavlink message


@dataclass(frozen=True, slots=True)
class _Setpoint:
    build: Builder
    set_at_s: float
    is_velocity: bool


class SetpointStream:
    """One vehicle's setpoint repeater; its task lives from the first setpoint to ``close``."""

    def __init__(self, conn: MavlinkConnection, sysid: int, compid: Callable[[], int]) -> None:
        self._conn = conn
        self._sysid = sysid
        self._compid = compid
        self._current: _Setpoint | None = None
        self._wakeup = asyncio.Event()
        self._last_sent_s = -math.inf
        self._task: asyncio.Task[None] | None = None
        self.sent = 0

    @property
    def active(self) -> bool:
        return self._current is not None

    def hold(self, build: Builder, *, is_velocity: bool) -> None:
        """Replace the held setpoint and send it at once."""
        self._current = _Setpoint(build, asyncio.get_running_loop().time(), is_velocity)
        self._send()
        self._wakeup.set()
        self.start()

    def stop(self) -> None:
        self._current = None

    def start(self) -> None:
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._loop(), name=f"setpoints sysid {self._sysid}")

    async def close(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task

    def _send(self) -> None:
        sp = self._current
        if sp is None:
            return
        now = asyncio.get_running_loop().time()
        if sp.is_velocity and now - sp.set_at_s > self._conn.config.velocity_hold_s:
            sysid, compid = self._sysid, self._compid()

            def hover(boot_ms: int) -> Any:
                return messages.velocity_target_ned(
                    sysid, compid, (0.0, 0.0, 0.0), time_boot_ms=boot_ms
                )

            sp = self._current = _Setpoint(hover, now, is_velocity=False)
        self._conn.send(self._sysid, sp.build(self._conn.boot_ms()))
        self._last_sent_s = now
        self.sent += 1

    async def _loop(self) -> None:
        period = self._conn.config.setpoint_period_s
        loop = asyncio.get_running_loop()
        while True:
            if self._current is None:
                self._wakeup.clear()
                await self._wakeup.wait()
                continue
            delay = self._last_sent_s + period - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            try:
                self._send()
            except (OSError, RuntimeError) as exc:
                self._conn.logger.warning("vehicle %d: setpoint not sent: %s", self._sysid, exc)
                await asyncio.sleep(period)
