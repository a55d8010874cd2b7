"""MavsdkLink: the VehicleLink of one system id, commanded through MAVSDK's plugins.

Control goes through MAVSDK (4.x native binding): arming, take-off, land, return and
hold through its ``Action`` plugin, setpoints and the switch to OFFBOARD through its
``Offboard`` plugin, parameters through ``Param``, missions, fences and rally points
through ``MissionRaw``, and the rest (any other mode, REQUEST_MESSAGE,
SET_MESSAGE_INTERVAL, a forced disarm) as COMMAND_LONG through ``MavlinkDirect``, which
waits for the COMMAND_ACK and hands us the vehicle's own MAV_RESULT (``MavsdkRequests``).
State is read from the shared socket's tracker (``ChannelState``), so ``latest()`` means
what it means for the pymavlink link.

Setpoints are held by a ``SetpointRepeater`` and re-sent at ``setpoint_period_s``. The
offboard plugin has no global position setpoint with a velocity feed-forward, which the
executor's carrots need: such a setpoint goes out as the SET_POSITION_TARGET_GLOBAL_INT
the pymavlink link would send, built by MAVSDK's ``MavlinkDirect``, and the plugin is
reset so that its own 20 Hz re-send of an older setpoint stops. A yaw rate with a
velocity setpoint is refused (UNSUPPORTED); a setpoint without a yaw keeps the current
heading (MAVSDK always sends one).
"""

from __future__ import annotations

import asyncio
import json
import math
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, Self

from mavsdk.plugins.mavlink_direct import (  # type: ignore[import-untyped]
    MavlinkDirectError,
    MavlinkMessage,
)
from mavsdk.plugins.offboard import (  # type: ignore[import-untyped]
    Offboard,
    OffboardError,
    PositionGlobalYaw,
    VelocityNedYaw,
)

from ground_station.links import messages
from ground_station.links.channel_state import is_airborne
from ground_station.links.errors import LinkError
from ground_station.links.flavours import AirborneStep, Flavour
from ground_station.links.mavsdk_requests import MavsdkRequests
from ground_station.links.mavsdk_setpoints import SetpointRepeater
from ground_station.links.types import AltitudeFrame, Telemetry

if TYPE_CHECKING:
    from ground_station.links.mavsdk_connection import MavsdkConnection

_ALT_TYPE = {
    AltitudeFrame.AMSL: PositionGlobalYaw.AltitudeType.AMSL,
    AltitudeFrame.RELATIVE_HOME: PositionGlobalYaw.AltitudeType.REL_HOME,
}


class MavsdkLink(MavsdkRequests):
    """``async with connection.link(sysid) as link: await link.arm()``."""

    def __init__(self, conn: MavsdkConnection, sysid: int) -> None:
        super().__init__(conn, sysid)
        cfg = conn.config
        self._plugin_setpoint = False  # the offboard plugin holds (and re-sends) a setpoint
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
                await self._action(label, self._start_offboard, done=reached)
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

    def _start_offboard(self, p: Any, callback: Callable[..., None]) -> None:
        # MAVSDK forgets the plugin's setpoint whenever a HEARTBEAT shows the vehicle out of
        # OFFBOARD (3 s after a start): hand it ours again right before asking
        self._stream.resend()
        p.offboard.start_async(callback)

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
