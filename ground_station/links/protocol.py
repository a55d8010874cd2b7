"""The VehicleLink contract (STYLE seam 3): what every backend offers, pymavlink or MAVSDK.

Commands are awaitables that return on success and raise a ``LinkError`` naming the
command, the system id and the result. ``telemetry()`` is an async iterator of frozen
``Telemetry`` snapshots, conflated (a slow reader sees the newest state, not a backlog);
``latest()`` is the cheap synchronous getter. Lifetimes are async context managers.

A ``LinkConnection`` is one endpoint; it may carry several vehicles (a radio or MAVProxy
output multiplexes system ids), each reached through ``link(sysid)``.

Setpoints (``goto_global``, ``set_velocity_ned``) are held by the link and re-sent at
the configured period until replaced, so one lost packet changes nothing and PX4's
OFFBOARD keeps its stream; a velocity setpoint decays to zero velocity after a bounded
hold, so a stalled caller never leaves a vehicle flying off. ``land``, ``rtl``, ``hold``
and ``disarm`` stop the stream.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Callable, Sequence
from typing import TYPE_CHECKING, Protocol, Self, runtime_checkable

from ground_station.links.flavours import Flavour
from ground_station.links.types import AltitudeFrame, MissionItem, MissionType, Telemetry

if TYPE_CHECKING:
    from ground_station.links.channel import Message, SystemChannel
    from ground_station.links.config import LinkConfig


class LinkWire(Protocol):
    """What a link needs of the connection it rides on, and all it sees of it: its
    settings, the channel of its system id, a way to send, the time base of what it
    sends, and a way to say it is done (MAVSDK's plugins likewise see a channel only)."""

    config: LinkConfig
    logger: logging.Logger

    def channel(self, sysid: int) -> SystemChannel: ...

    def send(
        self, sysid: int | None, msg: Message, *, raw: tuple[int, bytes] | None = None
    ) -> None: ...

    def boot_ms(self) -> int: ...

    def release(self, sysid: int) -> None:
        """The link of ``sysid`` is closed: the next ``link(sysid)`` makes a new one."""
        ...


@runtime_checkable
class VehicleLink(Protocol):
    @property
    def sysid(self) -> int: ...

    @property
    def flavour(self) -> Flavour: ...

    async def __aenter__(self) -> Self: ...

    async def __aexit__(self, *exc: object) -> None: ...

    # --- state --------------------------------------------------------------------------------
    def latest(self) -> Telemetry:
        """The newest snapshot (heartbeat_age_s computed now)."""
        ...

    def telemetry(self) -> AsyncIterator[Telemetry]:
        """A snapshot on every state change, newest only."""
        ...

    def message_counts(self) -> dict[str, int]:
        """Messages heard from this system so far, by type (the rates a ground station
        asked for are checked against their growth)."""
        ...

    async def wait_heartbeat(self, timeout_s: float = 5.0) -> Telemetry:
        """Wait for a HEARTBEAT that arrives after the call; LinkTimeoutError if none."""
        ...

    async def wait_until(
        self, predicate: Callable[[Telemetry], bool], *, timeout_s: float, what: str
    ) -> Telemetry:
        """The first snapshot satisfying ``predicate``; LinkTimeoutError naming ``what``."""
        ...

    # --- commands -----------------------------------------------------------------------------
    async def arm(self) -> None: ...

    async def disarm(self, *, force: bool = False) -> None: ...

    async def set_mode(self, name: str) -> None:
        """Select a mode by name (flavour aliases such as "LOITER" accepted); returns when the
        HEARTBEAT shows it."""
        ...

    async def takeoff(self, alt_m: float) -> None:
        """NAV_TAKEOFF to ``alt_m`` metres above home (converted to AMSL where PX4 wants it)."""
        ...

    async def goto_global(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        *,
        frame: AltitudeFrame,
        velocity_ned_mps: tuple[float, float, float] | None = None,
        yaw_deg: float | None = None,
    ) -> None:
        """Hold a global position setpoint (SET_POSITION_TARGET_GLOBAL_INT), streamed."""
        ...

    async def set_velocity_ned(
        self,
        north_mps: float,
        east_mps: float,
        down_mps: float,
        *,
        yaw_deg: float | None = None,
        yaw_rate_dps: float | None = None,
    ) -> None:
        """Hold a NED velocity setpoint, streamed for a bounded time then zero."""
        ...

    async def hold(self) -> None: ...

    async def land(self) -> None: ...

    async def rtl(self) -> None: ...

    async def param_get(self, name: str) -> float | int: ...

    async def param_set(self, name: str, value: float) -> float | int:
        """Set and return the value the vehicle echoed (equal to ``value`` as its type holds it)."""
        ...

    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: MissionType = MissionType.MISSION
    ) -> None: ...

    async def request_message(self, message: str | int) -> None:
        """MAV_CMD_REQUEST_MESSAGE; the answer lands in telemetry."""
        ...

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        """Stream ``message`` at ``rate_hz`` (0 stops it)."""
        ...

    async def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        """REQUEST_DATA_STREAM (ArduPilot's groups of messages): sent once, unanswered by
        design; what comes of it shows in the telemetry."""
        ...

    async def start_offboard_control(
        self, takeoff_alt_m: float, *, timeout_s: float = 60.0
    ) -> Telemetry:
        """Get airborne at ``takeoff_alt_m`` above home in the mode that takes position
        setpoints (PX4 OFFBOARD, ArduPilot GUIDED), holding position there."""
        ...


@runtime_checkable
class LinkConnection(Protocol):
    async def __aenter__(self) -> Self: ...

    async def __aexit__(self, *exc: object) -> None: ...

    def vehicles(self) -> list[int]:
        """System ids of the autopilots heard so far."""
        ...

    def keep_only(self, sysids: set[int] | frozenset[int]) -> None:
        """Believe only these system ids on this connection from now on."""
        ...

    async def wait_vehicles(self, count: int = 1, timeout_s: float = 10.0) -> list[int]: ...

    def link(self, sysid: int) -> VehicleLink: ...
