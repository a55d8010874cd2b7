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

import json
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from mavsdk.plugins.mavlink_direct import (
    MavlinkDirectError,
    MavlinkMessage,
)
from mavsdk.plugins.offboard import (
    Offboard,
    OffboardError,
    PositionGlobalYaw,
    VelocityNedYaw,
)

from ground_station.links import messages
from ground_station.links.channel_state import is_airborne
from ground_station.links.errors import CommandRejectedError, LinkError
from ground_station.links.link_base import Done
from ground_station.links.mavsdk_requests import MavsdkRequests
from ground_station.links.setpoints import SetpointRepeater
from ground_station.links.types import AltitudeFrame, Telemetry

# A HEARTBEAT still on its way when we hand MAVSDK our setpoint can make it forget that
# setpoint again before its start() looks (NO_SETPOINT_SET): a fresh setpoint, a new start.
OFFBOARD_START_ATTEMPTS = 3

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

    async def close(self) -> None:
        await self._stream.close()
        self._stop_setpoints()
        self._conn.release(self._sysid)

    # --- plumbing -----------------------------------------------------------------------------
    def _stop_setpoints(self) -> None:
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

    # --- commands (LinkBase's checks and confirmations around them) ---------------------------
    async def _send_arm(self, name: str, *, arm: bool, force: bool, done: Done) -> None:
        if force:  # MAVSDK's Action has no forced disarm: COMMAND_LONG with the magic
            await super()._send_arm(name, arm=arm, force=force, done=done)
        elif arm:
            await self._action(name, lambda p, cb: p.action.arm_async(cb), done=done)
        else:
            await self._action(name, lambda p, cb: p.action.disarm_async(cb), done=done)

    async def _switch_mode(self, mode: str, label: str, snap: Telemetry, done: Done) -> None:
        s = self.strategy
        if mode == s.setpoint_mode and self._stream.active and self._plugin_setpoint:
            for attempt in range(OFFBOARD_START_ATTEMPTS):
                try:
                    await self._action(label, self._start_offboard, done=done)
                    return
                except CommandRejectedError as e:
                    if e.result != "NO_SETPOINT_SET" or attempt == OFFBOARD_START_ATTEMPTS - 1:
                        raise
        elif mode == s.land_mode:
            await self._action(label, lambda p, cb: p.action.land_async(cb), done=done)
        elif mode == s.rtl_mode:
            await self._action(label, lambda p, cb: p.action.return_to_launch_async(cb), done=done)
        elif mode == s.hold_mode and s.mavsdk_hold_call:
            await self._action(label, lambda p, cb: p.action.hold_async(cb), done=done)
        else:  # MAVSDK has no "any mode" call: DO_SET_MODE, answered by the vehicle
            await super()._switch_mode(mode, label, snap, done)

    def _start_offboard(self, p: Any, callback: Callable[..., None]) -> None:
        # MAVSDK forgets the plugin's setpoint whenever a HEARTBEAT shows the vehicle out of
        # OFFBOARD (3 s after a start): hand it ours again right before asking
        self._stream.resend()
        p.offboard.start_async(callback)

    async def _takeoff(self, alt_m: float, name: str) -> None:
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
