"""SetpointRepeater: hold the latest setpoint of one vehicle and re-send it on a period.

Setpoints carry no acknowledgement, so repetition is what makes them robust: a lost
packet is replaced by the next copy one period later, and PX4's OFFBOARD sees the
steady stream it requires. A position setpoint is held until replaced or stopped. A
velocity setpoint is held for ``velocity_hold_s`` only, then replaced by zero velocity
(hover): a caller that stalls must not leave a vehicle flying off.

Both links use it. A setpoint is a zero-argument callable that sends one copy: the
pymavlink link encodes and sends a SET_POSITION_TARGET_* with a fresh time_boot_ms, the
MAVSDK link hands one setpoint to MAVSDK (a quick, non-blocking call: MAVSDK only queues
the packet). MAVSDK's offboard plugin re-sends by itself too, but at 20 Hz of wall time:
at ``--speedup 20`` that is 1 Hz of simulated time, below what PX4's COM_OF_LOSS_T (1 s)
needs, so the period here (``setpoint_period_s``, already divided by the speedup) is
what keeps the stream.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

Send = Callable[[], None]


@dataclass(frozen=True, slots=True)
class _Setpoint:
    send: Send
    set_at_s: float
    is_velocity: bool


class SetpointRepeater:
    """One vehicle's repeater; its task lives from the first setpoint to ``close``."""

    def __init__(
        self,
        *,
        period_s: float,
        velocity_hold_s: float,
        hover: Send,
        name: str,
        logger: logging.Logger,
    ) -> None:
        self._period_s = period_s
        self._velocity_hold_s = velocity_hold_s
        self._hover = hover
        self._name = name
        self._log = logger
        self._current: _Setpoint | None = None
        self._wakeup = asyncio.Event()
        self._last_sent_s = -math.inf
        self._task: asyncio.Task[None] | None = None
        self.sent = 0

    @property
    def active(self) -> bool:
        return self._current is not None

    def hold(self, send: Send, *, is_velocity: bool) -> None:
        """Replace the held setpoint and send it at once (errors reach the caller)."""
        now = asyncio.get_running_loop().time()
        send()
        self._current = _Setpoint(send, now, is_velocity)
        self._last_sent_s = now
        self.sent += 1
        self._wakeup.set()
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._loop(), name=f"setpoints {self._name}")

    def resend(self) -> None:
        """Send the held setpoint now (errors reach the caller)."""
        self._send()

    def stop(self) -> None:
        self._current = None

    async def close(self) -> None:
        self._current = None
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
        if sp.is_velocity and now - sp.set_at_s > self._velocity_hold_s:
            sp = self._current = _Setpoint(self._hover, now, is_velocity=False)
        self._last_sent_s = now
        sp.send()
        self.sent += 1

    async def _loop(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            if self._current is None:
                self._wakeup.clear()
                await self._wakeup.wait()
                continue
            delay = self._last_sent_s + self._period_s - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
                continue
            try:
                self._send()
            except Exception as exc:  # a closed socket, an OffboardError, MAVSDK destroyed
                self._log.warning("%s: setpoint not sent: %s", self._name, exc)
                await asyncio.sleep(self._period_s)
