"""LinkBase: what the pymavlink and the MAVSDK links share, above their ``ChannelState``.

The checks of the callers' arguments, arming and mode changes confirmed by the
HEARTBEAT, hold / land / rtl, REQUEST_MESSAGE and SET_MESSAGE_INTERVAL, and the
per-flavour "get airborne" sequence mean the same with either backend. A backend
supplies how things reach the vehicle: ``_command_long`` (one COMMAND_LONG, ACK awaited,
bounded retries), ``_send_arm``, ``_takeoff``, the setpoints (a ``SetpointRepeater`` in
``_stream``) and, where it has a better way than DO_SET_MODE, ``_switch_mode``.
"""

from __future__ import annotations

import asyncio
import math
from abc import ABC, abstractmethod
from collections.abc import Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Generic, Protocol, Self, TypeVar

from ground_station.links.channel_state import ChannelState
from ground_station.links.codec import message_id
from ground_station.links.errors import LinkError
from ground_station.links.flavours import AirborneStep
from ground_station.links.types import AltitudeFrame, Telemetry

if TYPE_CHECKING:
    from ground_station.links.protocol import LinkWire
    from ground_station.links.setpoints import SetpointRepeater

MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
FORCE_DISARM_MAGIC = 21196.0  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in the air
Done = Callable[[Telemetry], bool]


class _Closable(Protocol):
    async def close(self) -> None: ...


L = TypeVar("L", bound=_Closable)


class LinkRegistry(Generic[L]):
    """A connection's links: one object per system id, made on first use."""

    def __init__(self, make: Callable[[int], L]) -> None:
        self._make = make
        self._links: dict[int, L] = {}

    def get(self, sysid: int) -> L:
        if not 1 <= sysid <= 255:
            raise ValueError(f"sysid must be within 1..255, got {sysid}")
        link = self._links.get(sysid)
        if link is None:
            link = self._links[sysid] = self._make(sysid)
        return link

    def forget(self, sysid: int) -> None:
        """A link that closes leaves; the next ``get`` makes a new one."""
        self._links.pop(sysid, None)

    async def close_all(self) -> None:
        for link in list(self._links.values()):
            await link.close()  # each forgets itself


def _armed(t: Telemetry) -> bool:
    return t.armed


def _disarmed(t: Telemetry) -> bool:
    return not t.armed


class LinkBase(ChannelState, ABC):
    """The backend-independent half of a ``VehicleLink``."""

    _stream: SetpointRepeater

    def __init__(self, transport: LinkWire, sysid: int) -> None:
        super().__init__(transport, sysid)
        self._command_lock = asyncio.Lock()
        self._mission_lock = asyncio.Lock()
        self._steps: dict[AirborneStep, Callable[[float, float], Awaitable[None]]] = {
            AirborneStep.HOLD_SETPOINT: self._step_hold_setpoint,
            AirborneStep.WARM_UP_SETPOINTS: self._step_warm_up,
            AirborneStep.SET_SETPOINT_MODE: lambda a, t: self.set_mode(self.strategy.setpoint_mode),
            AirborneStep.ARM: lambda a, t: self.arm(),
            AirborneStep.TAKEOFF: lambda a, t: self.takeoff(a),
            AirborneStep.WAIT_ALTITUDE: self._step_wait_altitude,
        }

    # --- what a backend supplies --------------------------------------------------------------
    @abstractmethod
    async def close(self) -> None: ...

    @abstractmethod
    async def _command_long(
        self, name: str, command: int, params: Sequence[float], *, done: Done | None = None
    ) -> None:
        """One COMMAND_LONG, its ACK awaited; ``done`` tells a retry the effect is there."""

    @abstractmethod
    async def _takeoff(self, alt_m: float, name: str) -> None:
        """NAV_TAKEOFF to ``alt_m`` above home (checked), named ``name`` in errors."""

    # Each backend's own (signature in protocol.VehicleLink); the airborne sequence's
    # first step holds a position setpoint with it.
    goto_global: Callable[..., Awaitable[None]]

    async def _send_arm(self, name: str, *, arm: bool, force: bool, done: Done) -> None:
        await self._command_long(name, MAV_CMD_COMPONENT_ARM_DISARM, _arm_params(arm, force),
                                 done=done)  # fmt: skip

    async def _switch_mode(self, mode: str, label: str, snap: Telemetry, done: Done) -> None:
        """Ask for ``mode`` (not shown yet); MAVLink's own way is DO_SET_MODE."""
        params = self.strategy.mode_command(mode, snap.vehicle_type, armed=snap.armed)
        await self._command_long(label, MAV_CMD_DO_SET_MODE, params, done=done)

    def _stop_setpoints(self) -> None:
        self._stream.stop()

    # --- lifetime -----------------------------------------------------------------------------
    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def setpoints_sent(self) -> int:
        """How many setpoints this link has sent (repeats included)."""
        return self._stream.sent

    # --- commands -----------------------------------------------------------------------------
    async def arm(self) -> None:
        self._require_fresh_heartbeat("arm")
        await self._send_arm("arm", arm=True, force=False, done=_armed)
        await self._confirm(_armed, "arm")

    async def disarm(self, *, force: bool = False) -> None:
        await self._send_arm("disarm", arm=False, force=force, done=_disarmed)
        await self._confirm(_disarmed, "disarm")
        # Only now: a refused disarm (in the air) must not starve PX4's OFFBOARD stream.
        self._stop_setpoints()

    async def set_mode(self, name: str) -> None:
        self._require_vehicle(f"set_mode({name})")
        snap = self.latest()
        mode = self.strategy.canonical_mode(name, snap.vehicle_type)
        label = f"set_mode({mode})"

        def reached(t: Telemetry) -> bool:
            return t.mode == mode

        if snap.mode != mode:
            await self._switch_mode(mode, label, snap, reached)
        await self._confirm(reached, label)

    async def takeoff(self, alt_m: float) -> None:
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ValueError(f"takeoff alt_m must be a positive height above home, got {alt_m}")
        await self._takeoff(alt_m, f"takeoff({alt_m:g} m)")

    async def hold(self) -> None:
        if self.strategy.hold_in_setpoint_mode:
            await self._hold_in_setpoint_mode()
            return
        await self.set_mode(self.strategy.hold_mode or "HOLD")
        self._stop_setpoints()

    async def _hold_in_setpoint_mode(self) -> None:
        """Stay where the vehicle is: a position setpoint there, nothing else (no velocity
        feed-forward), streamed while we run and kept by the firmware when we stop."""
        self._require_vehicle("hold")
        await self.set_mode(self.strategy.setpoint_mode)
        pos = self.latest().position
        if pos is None:
            raise LinkError(f"hold on vehicle {self._sysid}: no position known to hold at",
                            command="hold", sysid=self._sysid, result="NO_POSITION")  # fmt: skip
        await self.goto_global(pos.lat_deg, pos.lon_deg, pos.alt_rel_m,
                               frame=AltitudeFrame.RELATIVE_HOME)  # fmt: skip

    async def land(self) -> None:
        await self.set_mode(self.strategy.land_mode or "LAND")
        self._stop_setpoints()

    async def rtl(self) -> None:
        await self.set_mode(self.strategy.rtl_mode or "RTL")
        self._stop_setpoints()

    async def request_message(self, message: str | int) -> None:
        msg_id = message_id(message)
        await self._command_long(f"request_message({message})", MAV_CMD_REQUEST_MESSAGE,
                                 (float(msg_id),))  # fmt: skip

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"rate_hz must be >= 0 (0 stops the message), got {rate_hz}")
        msg_id = message_id(message)
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        name = f"set_message_interval({message}, {rate_hz:g} Hz)"
        await self._command_long(name, MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval_us))

    # --- get airborne -------------------------------------------------------------------------
    async def start_offboard_control(
        self, takeoff_alt_m: float, *, timeout_s: float = 60.0
    ) -> Telemetry:
        if not (math.isfinite(takeoff_alt_m) and takeoff_alt_m > 0):
            raise ValueError(f"takeoff_alt_m must be positive, got {takeoff_alt_m}")
        self._require_vehicle("start_offboard_control")
        sequence = self.strategy.airborne_sequence
        if not sequence:
            raise LinkError(
                f"start_offboard_control on vehicle {self._sysid}: no known mode sequence for "
                f"a {self.flavour.value} autopilot",
                command="start_offboard_control",
                sysid=self._sysid,
                result="UNSUPPORTED",
            )
        await self.wait_until(
            lambda t: t.position is not None and t.home is not None,
            timeout_s=timeout_s,
            what="start_offboard_control: position and home known",
        )
        for step in sequence:
            await self._steps[step](takeoff_alt_m, timeout_s)
        return self.latest()

    async def _step_hold_setpoint(self, alt_m: float, timeout_s: float) -> None:
        pos = self.latest().position
        assert pos is not None  # checked by start_offboard_control
        await self.goto_global(pos.lat_deg, pos.lon_deg, alt_m, frame=AltitudeFrame.RELATIVE_HOME)

    async def _step_warm_up(self, alt_m: float, timeout_s: float) -> None:
        start = self._stream.sent
        cfg = self._transport.config
        need, period = cfg.offboard_warmup_setpoints, cfg.setpoint_period_s
        loop = asyncio.get_running_loop()
        deadline = loop.time() + period * (need + 2) + 1.0
        # Polling a counter the setpoint task bumps; an Event per send would cost more.
        while self._stream.sent - start < need and loop.time() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(period / 2)

    async def _step_wait_altitude(self, alt_m: float, timeout_s: float) -> None:
        floor_m = alt_m - max(0.5, 0.05 * alt_m)
        await self.wait_until(
            lambda t: t.position is not None and t.position.alt_rel_m >= floor_m,
            timeout_s=timeout_s,
            what=f"start_offboard_control: climb to {alt_m:g} m",
        )


def _arm_params(arm: bool, force: bool) -> tuple[float, ...]:
    if arm:
        return (1.0,)
    return (0.0, FORCE_DISARM_MAGIC) if force else (0.0,)
