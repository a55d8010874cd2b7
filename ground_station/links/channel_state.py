"""The state half of a VehicleLink, read from one ``SystemChannel`` of a ``LinkWire``.

Shared by the pymavlink and the MAVSDK links: both see the vehicle through the same
socket, tracker and clock, so ``latest()``, ``telemetry()`` and the waits mean the same
thing whichever backend sends the commands.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from typing import TYPE_CHECKING

from ground_station.links.errors import LinkError, LinkTimeoutError
from ground_station.links.flavours import Flavour, FlavourStrategy
from ground_station.links.tracker import MAV_COMP_ID_AUTOPILOT1
from ground_station.links.types import LandedState, Telemetry

if TYPE_CHECKING:
    from ground_station.links.protocol import LinkWire

_AIRBORNE = (LandedState.IN_AIR, LandedState.TAKEOFF)


class ChannelState:
    """``latest``, ``telemetry``, ``wait_heartbeat``, ``wait_until`` of one system id."""

    def __init__(self, transport: LinkWire, sysid: int) -> None:
        self._transport = transport
        self._sysid = sysid
        self._channel = transport.channel(sysid)

    @property
    def sysid(self) -> int:
        return self._sysid

    @property
    def flavour(self) -> Flavour:
        return self._channel.tracker.strategy.flavour

    @property
    def strategy(self) -> FlavourStrategy:
        return self._channel.tracker.strategy

    @property
    def _compid(self) -> int:
        return self._channel.tracker.autopilot_compid or MAV_COMP_ID_AUTOPILOT1

    def latest(self) -> Telemetry:
        return self._channel.snapshot()

    def message_counts(self) -> dict[str, int]:
        return dict(self._channel.tracker.heard_by_type)

    async def telemetry(self) -> AsyncIterator[Telemetry]:
        if self._channel.tracker.is_vehicle:
            yield self.latest()
        while True:
            await self._channel.changed()
            yield self.latest()

    async def wait_heartbeat(self, timeout_s: float = 5.0) -> Telemetry:
        event = self._channel.heartbeat_seen
        try:
            await asyncio.wait_for(event.wait(), timeout_s)
        except TimeoutError:
            raise LinkTimeoutError(
                f"wait_heartbeat on vehicle {self._sysid}: no HEARTBEAT within {timeout_s:g} s",
                command="wait_heartbeat",
                sysid=self._sysid,
            ) from None
        return self.latest()

    async def wait_until(
        self,
        predicate: Callable[[Telemetry], bool],
        *,
        timeout_s: float,
        what: str,
        result: str = "TIMEOUT",
    ) -> Telemetry:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not predicate(snap := self.latest()):
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise LinkTimeoutError(
                    f"{what} on vehicle {self._sysid}: not reached within {timeout_s:g} s "
                    f"(mode {snap.mode or '?'}, armed {snap.armed}, "
                    f"heartbeat age {age_text(snap.heartbeat_age_s)})",
                    command=what,
                    sysid=self._sysid,
                    result=result,
                )
            # Re-check at least every 0.25 s: ages and deadlines move without messages.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._channel.changed(), min(remaining, 0.25))
        return snap

    async def _confirm(self, predicate: Callable[[Telemetry], bool], what: str) -> None:
        await self.wait_until(
            predicate,
            timeout_s=self._transport.config.confirm_timeout_s,
            what=what,
            result="NOT_CONFIRMED",
        )

    def _require_vehicle(self, command: str) -> None:
        if not self._channel.tracker.is_vehicle:
            raise LinkError(
                f"{command} on vehicle {self._sysid}: no HEARTBEAT from it yet "
                "(wait_heartbeat() or connection.wait_vehicles() first)",
                command=command,
                sysid=self._sysid,
                result="NO_HEARTBEAT",
            )

    def _require_fresh_heartbeat(self, command: str) -> None:
        """Never arm on the strength of an old heartbeat: the vehicle may be gone."""
        self._require_vehicle(command)
        age_s = self.latest().heartbeat_age_s
        limit_s = self._transport.config.stale_heartbeat_s
        if age_s is None or age_s > limit_s:
            raise LinkError(
                f"{command} on vehicle {self._sysid}: last HEARTBEAT {age_text(age_s)} ago "
                f"(more than {limit_s:g} s); not arming a vehicle that is not heard",
                command=command,
                sysid=self._sysid,
                result="STALE_HEARTBEAT",
            )


def is_airborne(t: Telemetry) -> bool:
    if t.landed_state is not LandedState.UNDEFINED:
        return t.landed_state in _AIRBORNE
    return t.position is not None and t.position.alt_rel_m > 0.5


def age_text(age_s: float | None) -> str:
    return "never" if age_s is None else f"{age_s:.1f} s"
