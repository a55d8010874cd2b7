"""PymavlinkLink: the VehicleLink of one system id on a MavlinkConnection.

Commands go through ``commands.command_long`` (ACK armed before send, bounded retries,
state check before each retry); mode and arming changes return only once the HEARTBEAT
shows them, so ``latest()`` agrees with what just succeeded. Setpoints are held and
re-sent by a ``SetpointStream`` per link. Firmware differences come from the
vehicle's ``FlavourStrategy``, chosen by its HEARTBEAT.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Any, Self

from ground_station.links import commands, messages, mission
from ground_station.links.codec import message_id
from ground_station.links.errors import LinkError, LinkTimeoutError
from ground_station.links.flavours import AirborneStep, Flavour, FlavourStrategy
from ground_station.links.params import ParamClient, param_strategy
from ground_station.links.setpoints import SetpointStream
from ground_station.links.tracker import MAV_COMP_ID_AUTOPILOT1
from ground_station.links.types import (
    AltitudeFrame,
    LandedState,
    MissionItem,
    MissionType,
    Telemetry,
)

if TYPE_CHECKING:
    from ground_station.links.transport import MavlinkConnection

_AIRBORNE = (LandedState.IN_AIR, LandedState.TAKEOFF)
_NAN = math.nan


class PymavlinkLink:
    """``async with connection.link(sysid) as link: await link.arm()``."""

    def __init__(self, conn: MavlinkConnection, sysid: int) -> None:
        self._conn = conn
        self._sysid = sysid
        self._channel = conn.channel(sysid)
        self._command_lock = asyncio.Lock()
        self._mission_lock = asyncio.Lock()
        self._params = ParamClient(conn, sysid)
        self._stream = SetpointStream(conn, sysid, lambda: self._compid)
        self._steps: dict[AirborneStep, Callable[[float, float], Awaitable[None]]] = {
            AirborneStep.HOLD_SETPOINT: self._step_hold_setpoint,
            AirborneStep.WARM_UP_SETPOINTS: self._step_warm_up,
            AirborneStep.SET_SETPOINT_MODE: self._step_setpoint_mode,
            AirborneStep.ARM: self._step_arm,
            AirborneStep.TAKEOFF: self._step_takeoff,
            AirborneStep.WAIT_ALTITUDE: self._step_wait_altitude,
        }

    # --- lifetime ---------------------------------------------------------------------------
    async def __aenter__(self) -> Self:
        self._stream.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        await self._stream.close()
        self._conn._forget_link(self._sysid)

    # --- identity and state -----------------------------------------------------------------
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
                    f"heartbeat age {_age(snap.heartbeat_age_s)})",
                    command=what,
                    sysid=self._sysid,
                    result=result,
                )
            # Re-check at least every 0.25 s: ages and deadlines move without messages.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._channel.changed(), min(remaining, 0.25))
        return snap

    def _require_vehicle(self, command: str) -> None:
        if not self._channel.tracker.is_vehicle:
            raise LinkError(
                f"{command} on vehicle {self._sysid}: no HEARTBEAT from it yet "
                "(wait_heartbeat() or connection.wait_vehicles() first)",
                command=command,
                sysid=self._sysid,
                result="NO_HEARTBEAT",
            )

    async def _command(
        self,
        command: int,
        params: tuple[float, ...],
        *,
        name: str,
        done: Callable[[Telemetry], bool] | None = None,
    ) -> None:
        self._require_vehicle(name)
        check = None if done is None else (lambda: done(self.latest()))
        async with self._command_lock:
            await commands.command_long(
                self._conn, self._sysid, self._compid, command, params, name=name, done=check
            )

    async def _confirm(self, predicate: Callable[[Telemetry], bool], what: str) -> None:
        await self.wait_until(
            predicate,
            timeout_s=self._conn.config.confirm_timeout_s,
            what=what,
            result="NOT_CONFIRMED",
        )

    # --- commands ---------------------------------------------------------------------------
    async def arm(self) -> None:
        self._require_vehicle("arm")
        age_s = self.latest().heartbeat_age_s
        limit_s = self._conn.config.stale_heartbeat_s
        if age_s is None or age_s > limit_s:
            # Never arm on the strength of an old heartbeat: the vehicle may be gone.
            raise LinkError(
                f"arm on vehicle {self._sysid}: last HEARTBEAT {_age(age_s)} ago "
                f"(more than {limit_s:g} s); not arming a vehicle that is not heard",
                command="arm",
                sysid=self._sysid,
                result="STALE_HEARTBEAT",
            )
        await self._command(400, (1.0,), name="arm", done=lambda t: t.armed)
        await self._confirm(lambda t: t.armed, "arm")

    async def disarm(self, *, force: bool = False) -> None:
        params = (0.0, 21196.0) if force else (0.0,)  # 21196: the documented force magic
        await self._command(400, params, name="disarm", done=lambda t: not t.armed)
        await self._confirm(lambda t: not t.armed, "disarm")
        # Only now: a refused disarm (in the air) must not starve PX4's OFFBOARD stream.
        self._stream.stop()

    async def set_mode(self, name: str) -> None:
        self._require_vehicle(f"set_mode({name})")
        snap = self.latest()
        mode = self.strategy.canonical_mode(name, snap.vehicle_type)
        params = self.strategy.mode_command(mode, snap.vehicle_type, armed=snap.armed)
        label = f"set_mode({mode})"
        if snap.mode != mode:
            await self._command(176, params, name=label, done=lambda t: t.mode == mode)
        await self._confirm(lambda t: t.mode == mode, label)

    async def takeoff(self, alt_m: float) -> None:
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ValueError(f"takeoff alt_m must be a positive height above home, got {alt_m}")
        self._require_vehicle("takeoff")
        home = self.latest().home
        try:
            param7 = self.strategy.takeoff_param7(alt_m, home.alt_amsl_m if home else None)
        except ValueError as exc:
            raise LinkError(
                f"takeoff on vehicle {self._sysid}: {exc}",
                command="takeoff",
                sysid=self._sysid,
                result="NO_HOME",
            ) from None
        # NaN: "keep current" for yaw and position (PX4); ArduPilot ignores them.
        params = (0.0, 0.0, 0.0, _NAN, _NAN, _NAN, param7)
        await self._command(22, params, name=f"takeoff({alt_m:g} m)", done=_is_airborne)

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
        sysid, compid = self._sysid, self._compid
        messages.position_target_global(  # validate now, in the caller's frame
            sysid, compid, lat_deg, lon_deg, alt_m, frame=frame,
            velocity_ned_mps=velocity_ned_mps, yaw_deg=yaw_deg,
        )  # fmt: skip

        def build(boot_ms: int) -> Any:
            return messages.position_target_global(
                sysid, compid, lat_deg, lon_deg, alt_m, frame=frame,
                velocity_ned_mps=velocity_ned_mps, yaw_deg=yaw_deg, time_boot_ms=boot_ms,
            )  # fmt: skip

        self._require_vehicle("goto_global")
        self._stream.hold(build, is_velocity=False)

    async def set_velocity_ned(
        self,
        north_mps: float,
        east_mps: float,
        down_mps: float,
        *,
        yaw_deg: float | None = None,
        yaw_rate_dps: float | None = None,
    ) -> None:
        sysid, compid, vel = self._sysid, self._compid, (north_mps, east_mps, down_mps)
        messages.velocity_target_ned(sysid, compid, vel, yaw_deg=yaw_deg, yaw_rate_dps=yaw_rate_dps)

        def build(boot_ms: int) -> Any:
            return messages.velocity_target_ned(
                sysid, compid, vel, yaw_deg=yaw_deg, yaw_rate_dps=yaw_rate_dps, time_boot_ms=boot_ms
            )

        self._require_vehicle("set_velocity_ned")
        self._stream.hold(build, is_velocity=True)

    async def hold(self) -> None:
        await self.set_mode(self.strategy.hold_mode or "HOLD")
        self._stream.stop()

    async def land(self) -> None:
        await self.set_mode(self.strategy.land_mode or "LAND")
        self._stream.stop()

    async def rtl(self) -> None:
        await self.set_mode(self.strategy.rtl_mode or "RTL")
        self._stream.stop()

    async def param_get(self, name: str) -> float | int:
        self._require_vehicle(f"param_get({name})")
        return await self._params.get(name, self._compid, self._param_strategy())

    async def param_set(self, name: str, value: float) -> float | int:
        self._require_vehicle(f"param_set({name})")
        return await self._params.set(name, value, self._compid, self._param_strategy())

    def _param_strategy(self) -> FlavourStrategy:
        return param_strategy(self.strategy, self._channel.tracker.capabilities)

    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: MissionType = MissionType.MISSION
    ) -> None:
        self._require_vehicle("upload_mission")
        wire = mission.wire_items(items, mission_type, self.strategy, self.latest().home)
        async with self._mission_lock:
            await mission.upload(self._conn, self._sysid, self._compid, wire, mission_type)

    async def request_message(self, message: str | int) -> None:
        msg_id = message_id(message)
        await self._command(512, (float(msg_id),), name=f"request_message({message})")

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"rate_hz must be >= 0 (0 stops the message), got {rate_hz}")
        msg_id = message_id(message)
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        await self._command(
            511,
            (float(msg_id), interval_us),
            name=f"set_message_interval({message}, {rate_hz:g} Hz)",
        )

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
        need = self._conn.config.offboard_warmup_setpoints
        period = self._conn.config.setpoint_period_s
        loop = asyncio.get_running_loop()
        deadline = loop.time() + period * (need + 2) + 1.0
        # Polling a counter the setpoint task bumps; an Event per send would cost more.
        while self._stream.sent - start < need and loop.time() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(period / 2)

    async def _step_setpoint_mode(self, alt_m: float, timeout_s: float) -> None:
        await self.set_mode(self.strategy.setpoint_mode)

    async def _step_arm(self, alt_m: float, timeout_s: float) -> None:
        await self.arm()

    async def _step_takeoff(self, alt_m: float, timeout_s: float) -> None:
        await self.takeoff(alt_m)

    async def _step_wait_altitude(self, alt_m: float, timeout_s: float) -> None:
        floor_m = alt_m - max(0.5, 0.05 * alt_m)
        await self.wait_until(
            lambda t: t.position is not None and t.position.alt_rel_m >= floor_m,
            timeout_s=timeout_s,
            what=f"start_offboard_control: climb to {alt_m:g} m",
        )

    @property
    def setpoints_sent(self) -> int:
        """How many setpoint packets this link has sent (stream repeats included)."""
        return self._stream.sent


def _is_airborne(t: Telemetry) -> bool:
    if t.landed_state is not LandedState.UNDEFINED:
        return t.landed_state in _AIRBORNE
    return t.position is not None and t.position.alt_rel_m > 0.5


def _age(age_s: float | None) -> str:
    return "never" if age_s is None else f"{age_s:.1f} s"
