"""MavsdkLink: the VehicleLink of one system id, commanded through MAVSDK's plugins.

Control goes through MAVSDK (4.x native binding): arming, take-off, land, return and
hold through its ``Action`` plugin, setpoints and the switch to OFFBOARD through its
``Offboard`` plugin, parameters through ``Param``, missions, fences and rally points
through ``MissionRaw``, and the rest (any other mode, REQUEST_MESSAGE,
SET_MESSAGE_INTERVAL, a forced disarm) as COMMAND_LONG through ``MavlinkDirect``, which
waits for the COMMAND_ACK and hands us the vehicle's own MAV_RESULT. State is read from
the shared socket's tracker (``ChannelState``), so ``latest()`` means what it means for
the pymavlink link. Every MAVSDK request is bounded by a timeout; a TIMEOUT is retried
(after a look at the state: the first attempt may have worked), any other refusal
raises at once. Errors are our ``LinkError`` family, naming the command, the system id
and MAVSDK's (or the vehicle's) result.

Not expressible through MAVSDK's offboard plugin: a velocity feed-forward on a global
position setpoint (``goto_global(velocity_ned_mps=...)`` sends the position only) and a
yaw rate on a velocity setpoint (refused as UNSUPPORTED). A setpoint without a yaw
keeps the vehicle's current heading (MAVSDK always sends one).
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

from mavsdk.plugins.action import Action  # type: ignore[import-untyped]
from mavsdk.plugins.mavlink_direct import (  # type: ignore[import-untyped]
    MavlinkDirect,
    MavlinkDirectError,
    MavlinkDirectResult,
    MavlinkMessage,
)
from mavsdk.plugins.mission_raw import MissionItem as RawItem  # type: ignore[import-untyped]
from mavsdk.plugins.mission_raw import MissionRaw  # type: ignore[import-untyped]
from mavsdk.plugins.offboard import (  # type: ignore[import-untyped]
    Offboard,
    OffboardError,
    PositionGlobalYaw,
    VelocityNedYaw,
)
from mavsdk.plugins.param import Param, ParamError, ParamResult  # type: ignore[import-untyped]

from ground_station.links import messages, mission
from ground_station.links.channel_state import ChannelState, is_airborne
from ground_station.links.codec import enum_name, message_id
from ground_station.links.commands import REASON_GRACE_S, said
from ground_station.links.errors import (
    CommandRejectedError,
    LinkError,
    LinkTimeoutError,
    MissionRejectedError,
    ParamRejectedError,
)
from ground_station.links.flavours import AirborneStep, Flavour
from ground_station.links.mavsdk_setpoints import SetpointRepeater
from ground_station.links.types import AltitudeFrame, MissionItem, MissionType, Telemetry

if TYPE_CHECKING:
    from ground_station.links.mavsdk_connection import MavsdkConnection

Rejection = type[LinkError]
_ALT_TYPE = {
    AltitudeFrame.AMSL: PositionGlobalYaw.AltitudeType.AMSL,
    AltitudeFrame.RELATIVE_HOME: PositionGlobalYaw.AltitudeType.REL_HOME,
}
# MAVSDK result names that mean "no answer": retried like a lost COMMAND_ACK.
_NO_ANSWER = frozenset({"TIMEOUT", "BUSY"})
# MAVSDK spells some results its own way; ours are the MAVLink names.
_RESULT_NAMES = {"COMMAND_DENIED": "DENIED"}
_UPLOADS = {
    MissionType.MISSION: "upload_mission_async",
    MissionType.FENCE: "upload_geofence_async",
    MissionType.RALLY: "upload_rally_points_async",
}
DISCOVERY_TIMEOUT_S = 5.0  # for MAVSDK to register a system our socket has already heard


@dataclass(slots=True)
class _Plugins:
    system: Any
    action: Any
    offboard: Any
    param: Any
    mission: Any
    direct: Any


class MavsdkLink(ChannelState):
    """``async with connection.link(sysid) as link: await link.arm()``."""

    def __init__(self, conn: MavsdkConnection, sysid: int) -> None:
        super().__init__(conn.transport, sysid)
        self._conn = conn
        self._bridge = conn.bridge
        cfg = conn.config
        # MAVSDK's own attempts (1 + 3 retries at its timeout) fit well inside this.
        self._call_timeout_s = 5 * cfg.command_timeout_s + 1.0
        self._command_lock = asyncio.Lock()
        self._mission_lock = asyncio.Lock()
        self._plugins: _Plugins | None = None
        self._plugin_setpoint = False  # the offboard plugin holds (and re-sends) a setpoint
        self._param_is_int: dict[str, bool] = {}
        self._stream = SetpointRepeater(
            period_s=cfg.setpoint_period_s,
            velocity_hold_s=cfg.velocity_hold_s,
            hover=self._send_hover,
            name=f"vehicle {sysid}",
            logger=conn.transport.logger,
        )
        self._steps: dict[AirborneStep, Callable[[float, float], Awaitable[None]]] = {
            AirborneStep.HOLD_SETPOINT: self._step_hold_setpoint,
            AirborneStep.WARM_UP_SETPOINTS: self._step_warm_up,
            AirborneStep.SET_SETPOINT_MODE: lambda a, t: self.set_mode(self.strategy.setpoint_mode),
            AirborneStep.ARM: lambda a, t: self.arm(),
            AirborneStep.TAKEOFF: lambda a, t: self.takeoff(a),
            AirborneStep.WAIT_ALTITUDE: self._step_wait_altitude,
        }

    # --- lifetime ---------------------------------------------------------------------------
    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def close(self) -> None:
        await self._stream.close()
        self._stop_offboard_stream()
        self._conn._forget_link(self._sysid)

    @property
    def setpoints_sent(self) -> int:
        """Setpoints this link has handed to MAVSDK (repeats included)."""
        return self._stream.sent

    # --- plumbing -----------------------------------------------------------------------------
    async def _p(self, command: str) -> _Plugins:
        self._require_vehicle(command)
        if self._plugins is None:
            system = await self._bridge.system(self._sysid, DISCOVERY_TIMEOUT_S)
            if self._plugins is None:
                self._plugins = _Plugins(
                    system, Action(system), Offboard(system), Param(system),
                    MissionRaw(system), MavlinkDirect(system),
                )  # fmt: skip
        return self._plugins

    def _stop_offboard_stream(self) -> None:
        self._stream.stop()
        self._leave_plugin_setpoints()

    def _leave_plugin_setpoints(self) -> None:
        """MAVSDK re-sends the plugin's last setpoint at 20 Hz until the plugin goes: so
        when we stop, or stream setpoints the plugin does not hold, it gets a new one."""
        p = self._plugins
        if self._plugin_setpoint and p is not None and not self._bridge.closed:
            p.offboard.destroy()
            p.offboard = Offboard(p.system)
        self._plugin_setpoint = False

    async def _attempts(
        self,
        name: str,
        once: Callable[[], Awaitable[str]],
        *,
        retries: int,
        done: Callable[[Telemetry], bool] | None = None,
        rejection: Rejection = CommandRejectedError,
    ) -> None:
        """``once`` returns MAVSDK's result name; SUCCESS returns, TIMEOUT/BUSY retry."""
        loop = asyncio.get_running_loop()
        texts: list[str] = []
        attempts, last = 0, "TIMEOUT"
        with self._channel.subscribe({"STATUSTEXT"}, lambda m: True) as sub:
            for attempt in range(retries + 1):
                if attempt > 0 and done is not None and done(self.latest()):
                    return  # the earlier attempt worked; only its answer went missing
                attempts += 1
                try:
                    last = await once()
                except LinkTimeoutError:
                    last = "TIMEOUT"
                if last == "SUCCESS":
                    return
                if last in _NO_ANSWER:
                    continue
                if attempt > 0 and done is not None and done(self.latest()):
                    return
                grace = loop.time() + REASON_GRACE_S  # the reason may trail the refusal
                while (msg := await sub.get(grace)) is not None:
                    texts.append(_text(msg))
                result = _RESULT_NAMES.get(last, last)
                raise rejection(
                    f"{name} on vehicle {self._sysid}: {result}{said(texts)}",
                    command=name,
                    sysid=self._sysid,
                    result=result,
                )
            while (msg := await sub.get(loop.time())) is not None:
                texts.append(_text(msg))
        if done is not None and done(self.latest()):
            return
        raise LinkTimeoutError(
            f"{name} on vehicle {self._sysid}: no answer through MAVSDK after {attempts} "
            f"attempts ({last}){said(texts)}",
            command=name,
            sysid=self._sysid,
            attempts=attempts,
        )

    async def _action(
        self, name: str, start: Callable[[Any, Callable[..., None]], None],
        *, done: Callable[[Telemetry], bool] | None = None,
    ) -> None:  # fmt: skip
        """One Action/Offboard request (``start(plugins, callback)``), with retries."""
        p = await self._p(name)

        async def once() -> str:
            (result,) = await self._bridge.call(
                lambda cb: start(p, cb), timeout_s=self._call_timeout_s, what=name,
                sysid=self._sysid,
            )  # fmt: skip
            return str(result.name)

        async with self._command_lock:
            await self._attempts(name, once, retries=self._conn.config.command_retries, done=done)

    async def _direct_command(
        self, name: str, command: int, params: Sequence[float],
        *, done: Callable[[Telemetry], bool] | None = None,
    ) -> None:  # fmt: skip
        """COMMAND_LONG through MavlinkDirect; the vehicle's MAV_RESULT decides."""
        p = await self._p(name)
        cfg = self._conn.config
        padded = [*map(float, params), *([0.0] * (7 - len(params)))]
        fields = {"target_system": self._sysid, "target_component": self._compid,
                  "command": command, "confirmation": 0}  # fmt: skip
        fields.update({f"param{i + 1}": v for i, v in enumerate(padded)})
        msg = MavlinkMessage("COMMAND_LONG", cfg.gcs_sysid, cfg.gcs_compid, self._sysid,
                             self._compid, json.dumps(fields))  # fmt: skip

        async def once() -> str:
            result, ack = await self._bridge.call(
                lambda cb: p.direct.send_command_async(msg, cb),
                timeout_s=self._call_timeout_s, what=name, sysid=self._sysid,
            )  # fmt: skip
            if result != MavlinkDirectResult.SUCCESS:
                return str(result.name)
            code = json.loads(ack.fields_json or "{}").get("result", -1)
            return "SUCCESS" if code == 0 else enum_name("MAV_RESULT", code)

        async with self._command_lock:
            await self._attempts(name, once, retries=cfg.command_retries, done=done)

    # --- commands ---------------------------------------------------------------------------
    async def arm(self) -> None:
        self._require_fresh_heartbeat("arm")
        await self._action("arm", lambda p, cb: p.action.arm_async(cb), done=lambda t: t.armed)
        await self._confirm(lambda t: t.armed, "arm")

    async def disarm(self, *, force: bool = False) -> None:
        if force:  # 21196: the documented force magic; MAVSDK's Action has no forced disarm
            await self._direct_command("disarm", 400, (0.0, 21196.0), done=lambda t: not t.armed)
        else:
            await self._action(
                "disarm", lambda p, cb: p.action.disarm_async(cb), done=lambda t: not t.armed
            )
        await self._confirm(lambda t: not t.armed, "disarm")
        self._stop_offboard_stream()

    async def set_mode(self, name: str) -> None:
        self._require_vehicle(f"set_mode({name})")
        snap, s = self.latest(), self.strategy
        mode = s.canonical_mode(name, snap.vehicle_type)
        label = f"set_mode({mode})"

        def reached(t: Telemetry) -> bool:
            return t.mode == mode

        if snap.mode != mode:
            if mode == s.setpoint_mode and self._stream.active and self._plugin_setpoint:
                await self._action(label, lambda p, cb: p.offboard.start_async(cb), done=reached)
            elif mode == s.land_mode:
                await self._action(label, lambda p, cb: p.action.land_async(cb), done=reached)
            elif mode == s.rtl_mode:
                rtl = lambda p, cb: p.action.return_to_launch_async(cb)  # noqa: E731
                await self._action(label, rtl, done=reached)
            elif mode == s.hold_mode and self.flavour is Flavour.PX4:
                await self._action(label, lambda p, cb: p.action.hold_async(cb), done=reached)
            else:  # MAVSDK has no "any mode" call: DO_SET_MODE, answered by the vehicle
                params = s.mode_command(mode, snap.vehicle_type, armed=snap.armed)
                await self._direct_command(label, 176, params, done=reached)
        await self._confirm(reached, label)

    async def takeoff(self, alt_m: float) -> None:
        if not (math.isfinite(alt_m) and alt_m > 0):
            raise ValueError(f"takeoff alt_m must be a positive height above home, got {alt_m}")
        name = f"takeoff({alt_m:g} m)"
        # MAVSDK takes the height above home (PX4: it sets MIS_TAKEOFF_ALT).
        await self._action(name, lambda p, cb: p.action.set_takeoff_altitude_async(alt_m, cb))
        await self._action(name, lambda p, cb: p.action.takeoff_async(cb), done=is_airborne)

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
        messages.position_target_global(  # validate now, in the caller's frame
            self._sysid, self._compid, lat_deg, lon_deg, alt_m, frame=frame,
            velocity_ned_mps=velocity_ned_mps, yaw_deg=yaw_deg,
        )  # fmt: skip
        p = await self._p("goto_global")
        if velocity_ned_mps is None:
            alt_type = _ALT_TYPE[frame]
            target = PositionGlobalYaw(lat_deg, lon_deg, alt_m, self._yaw(yaw_deg), alt_type)
            self._plugin_setpoint = True
            self._hold("goto_global", lambda: p.offboard.set_position_global(target))
            return
        # The offboard plugin has no global setpoint with a velocity feed-forward (the
        # executor's carrots need one): MAVSDK sends the same SET_POSITION_TARGET_GLOBAL_INT
        # the pymavlink link would, through MavlinkDirect.
        self._leave_plugin_setpoints()
        fields = messages.position_target_global(
            self._sysid, self._compid, lat_deg, lon_deg, alt_m, frame=frame,
            velocity_ned_mps=velocity_ned_mps, yaw_deg=yaw_deg,
        ).to_dict()  # fmt: skip
        fields.pop("mavpackettype", None)
        cfg = self._conn.config

        def send() -> None:
            fields["time_boot_ms"] = self._transport.boot_ms() & 0xFFFFFFFF
            p.direct.send_message(
                MavlinkMessage(
                    "SET_POSITION_TARGET_GLOBAL_INT",
                    cfg.gcs_sysid,
                    cfg.gcs_compid,
                    self._sysid,
                    self._compid,
                    json.dumps(fields),
                )
            )

        self._hold("goto_global", send)

    async def set_velocity_ned(
        self,
        north_mps: float,
        east_mps: float,
        down_mps: float,
        *,
        yaw_deg: float | None = None,
        yaw_rate_dps: float | None = None,
    ) -> None:
        vel = (north_mps, east_mps, down_mps)
        messages.velocity_target_ned(self._sysid, self._compid, vel, yaw_deg=yaw_deg)
        if yaw_rate_dps is not None:
            raise LinkError(
                f"set_velocity_ned on vehicle {self._sysid}: MAVSDK's offboard plugin takes no "
                "yaw rate with a NED velocity; give yaw_deg instead",
                command="set_velocity_ned",
                sysid=self._sysid,
                result="UNSUPPORTED",
            )
        p = await self._p("set_velocity_ned")
        target = VelocityNedYaw(*vel, self._yaw(yaw_deg))
        self._plugin_setpoint = True
        self._hold("set_velocity_ned", lambda: p.offboard.set_velocity_ned(target), velocity=True)

    def _yaw(self, yaw_deg: float | None) -> float:
        if yaw_deg is not None:
            return yaw_deg
        heading = self.latest().heading_deg
        return 0.0 if heading is None else heading

    def _hold(self, name: str, send: Callable[[], None], *, velocity: bool = False) -> None:
        try:
            self._stream.hold(send, is_velocity=velocity)
        except (OffboardError, MavlinkDirectError, RuntimeError) as exc:
            result = getattr(getattr(exc, "result", None), "name", "FAILED")
            raise LinkError(
                f"{name} on vehicle {self._sysid}: MAVSDK refused the setpoint: {result}",
                command=name,
                sysid=self._sysid,
                result=result,
            ) from None

    def _send_hover(self) -> None:
        p = self._plugins
        if p is not None:
            self._plugin_setpoint = True
            p.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, self._yaw(None)))

    async def hold(self) -> None:
        await self.set_mode(self.strategy.hold_mode or "HOLD")
        self._stop_offboard_stream()

    async def land(self) -> None:
        await self.set_mode(self.strategy.land_mode or "LAND")
        self._stop_offboard_stream()

    async def rtl(self) -> None:
        await self.set_mode(self.strategy.rtl_mode or "RTL")
        self._stop_offboard_stream()

    async def request_message(self, message: str | int) -> None:
        msg_id = message_id(message)
        await self._direct_command(f"request_message({message})", 512, (float(msg_id),))

    async def set_message_interval(self, message: str | int, rate_hz: float) -> None:
        if not (math.isfinite(rate_hz) and rate_hz >= 0):
            raise ValueError(f"rate_hz must be >= 0 (0 stops the message), got {rate_hz}")
        msg_id = message_id(message)
        interval_us = -1.0 if rate_hz == 0 else 1e6 / rate_hz
        name = f"set_message_interval({message}, {rate_hz:g} Hz)"
        await self._direct_command(name, 511, (float(msg_id), interval_us))

    # --- parameters ---------------------------------------------------------------------------
    async def param_get(self, name: str) -> float | int:
        label = f"param_get({name})"
        p = await self._p(label)
        known = self._param_is_int.get(name)
        for as_int in (True, False) if known is None else (known,):
            fn = p.param.get_param_int if as_int else p.param.get_param_float
            try:
                value = await self._param_call(label, fn, name)
            except ParamError as exc:
                if exc.result == ParamResult.WRONG_TYPE and known is None and as_int:
                    continue  # a float parameter: ask again as one
                raise self._param_error(label, exc) from None
            self._param_is_int[name] = as_int
            return int(value) if as_int else float(value)
        raise AssertionError("unreachable: the float attempt returns or raises")

    async def param_set(self, name: str, value: float) -> float | int:
        label = f"param_set({name})"
        p = await self._p(label)
        if name not in self._param_is_int:
            await self.param_get(name)  # learn its type
        if self._param_is_int[name]:
            if not (math.isfinite(value) and value == int(value)):
                raise ValueError(f"{name} is an integer parameter, got {value}")
            fn, arg = p.param.set_param_int, int(value)
        else:
            fn, arg = p.param.set_param_float, float(value)
        try:
            await self._param_call(label, fn, name, arg)
        except ParamError as exc:
            raise self._param_error(label, exc) from None
        return await self.param_get(name)  # what the vehicle holds now

    async def _param_call(self, label: str, fn: Callable[..., Any], *args: Any) -> Any:
        """A blocking Param call; TIMEOUT retried ``param_retries`` times."""
        retries = self._conn.config.param_retries
        for attempt in range(retries + 1):
            try:
                return await self._bridge.call_blocking(
                    fn, *args, timeout_s=self._call_timeout_s, what=label, sysid=self._sysid
                )
            except ParamError as exc:
                if exc.result != ParamResult.TIMEOUT or attempt == retries:
                    raise
            except LinkTimeoutError:
                if attempt == retries:
                    raise
        raise AssertionError("unreachable")

    def _param_error(self, label: str, exc: Any) -> LinkError:
        result = str(exc.result.name)
        cls = LinkTimeoutError if result == "TIMEOUT" else ParamRejectedError
        return cls(
            f"{label} on vehicle {self._sysid}: {result} (MAVSDK {exc.origin})",
            command=label,
            sysid=self._sysid,
            result=result,
        )

    # --- missions -----------------------------------------------------------------------------
    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: MissionType = MissionType.MISSION
    ) -> None:
        label = "upload_mission" if mission_type is MissionType.MISSION else (
            f"upload_mission({mission_type.name.lower()})"
        )  # fmt: skip
        p = await self._p(label)
        wire = mission.wire_items(items, mission_type, self.strategy, self.latest().home)
        raw = [_raw_item(i, item, mission_type) for i, item in enumerate(wire)]
        start = getattr(p.mission, _UPLOADS[mission_type])
        cfg = self._conn.config
        bound_s = self._call_timeout_s * (len(raw) + 2)

        async def once() -> str:
            (result,) = await self._bridge.call(
                lambda cb: start(raw, cb), timeout_s=bound_s, what=label, sysid=self._sysid
            )
            return str(result.name)

        async with self._mission_lock:
            await self._attempts(
                label, once, retries=cfg.mission_retries, rejection=MissionRejectedError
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
        while self._stream.sent - start < need and loop.time() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(period / 2)

    async def _step_wait_altitude(self, alt_m: float, timeout_s: float) -> None:
        floor_m = alt_m - max(0.5, 0.05 * alt_m)
        await self.wait_until(
            lambda t: t.position is not None and t.position.alt_rel_m >= floor_m,
            timeout_s=timeout_s,
            what=f"start_offboard_control: climb to {alt_m:g} m",
        )


def _raw_item(seq: int, item: MissionItem, mission_type: MissionType) -> Any:
    x, y = messages.lat_lon_int(item.lat_deg, item.lon_deg)
    # MAVSDK insists on one current item in a mission (CURRENT_INVALID otherwise).
    current = 1 if seq == 0 and mission_type is MissionType.MISSION else 0
    return RawItem(
        seq=seq, frame=messages.MISSION_FRAME[item.frame], command=item.command, current=current,
        autocontinue=1 if item.autocontinue else 0, param1=float(item.param1),
        param2=float(item.param2), param3=float(item.param3), param4=float(item.param4),
        x=x, y=y, z=float(item.alt_m), mission_type=int(mission_type),
    )  # fmt: skip


def _text(msg: Any) -> str:
    text = msg.text
    return text.decode(errors="replace") if isinstance(text, bytes) else str(text)
