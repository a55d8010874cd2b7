"""PymavlinkLink: the VehicleLink of one system id on a LinkWire.

Commands go through ``commands.command_long`` (ACK armed before send, bounded retries,
state check before each retry); mode and arming changes return only once the HEARTBEAT
shows them, so ``latest()`` agrees with what just succeeded (``LinkBase``). Setpoints
are SET_POSITION_TARGET_* packets built here, held and re-sent by a
``SetpointRepeater``. Firmware differences come from the vehicle's ``FlavourStrategy``,
chosen by its HEARTBEAT.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from ground_station.links import commands, messages, mission
from ground_station.links.channel_state import is_airborne
from ground_station.links.errors import LinkError
from ground_station.links.flavours import FlavourStrategy
from ground_station.links.link_base import MAV_CMD_NAV_TAKEOFF, Done, LinkBase
from ground_station.links.params import ParamClient, param_strategy
from ground_station.links.setpoints import SetpointRepeater
from ground_station.links.types import AltitudeFrame, MissionItem, MissionType

if TYPE_CHECKING:
    from ground_station.links.protocol import LinkWire

_NAN = math.nan
Builder = Callable[[int], Any]  # time_boot_ms -> a pymavlink message


class PymavlinkLink(LinkBase):
    """``async with connection.link(sysid) as link: await link.arm()``."""

    def __init__(self, conn: LinkWire, sysid: int) -> None:
        super().__init__(conn, sysid)
        self._params = ParamClient(conn, sysid)
        cfg = conn.config
        self._stream = SetpointRepeater(
            period_s=cfg.setpoint_period_s,
            velocity_hold_s=cfg.velocity_hold_s,
            hover=self._send_hover,
            name=f"vehicle {sysid}",
            logger=conn.logger,
        )

    async def close(self) -> None:
        await self._stream.close()
        self._transport.release(self._sysid)

    # --- what LinkBase asks of a backend ------------------------------------------------------
    async def _command_long(
        self, name: str, command: int, params: Sequence[float], *, done: Done | None = None
    ) -> None:
        self._require_vehicle(name)
        check = None if done is None else (lambda: done(self.latest()))
        async with self._command_lock:
            await commands.command_long(self._transport, self._sysid, self._compid, command,
                                        tuple(params), name=name, done=check)  # fmt: skip

    async def _takeoff(self, alt_m: float, name: str) -> None:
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
        await self._command_long(name, MAV_CMD_NAV_TAKEOFF, params, done=is_airborne)

    # --- setpoints ----------------------------------------------------------------------------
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
        self._stream.hold(lambda: self._send(build), is_velocity=False)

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
        self._stream.hold(lambda: self._send(build), is_velocity=True)

    def _send(self, build: Builder) -> None:
        """One copy of a setpoint, stamped with the time of its sending."""
        self._transport.send(self._sysid, build(self._transport.boot_ms()))

    def _send_hover(self) -> None:
        sysid, compid = self._sysid, self._compid
        self._send(lambda boot_ms: messages.velocity_target_ned(
            sysid, compid, (0.0, 0.0, 0.0), time_boot_ms=boot_ms))  # fmt: skip

    async def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        self._require_vehicle(f"request_data_stream({stream_id}, {rate_hz} Hz)")
        msg = messages.request_data_stream(self._sysid, self._compid, stream_id, rate_hz)
        self._transport.send(self._sysid, msg)

    # --- parameters and missions --------------------------------------------------------------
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
            await mission.upload(self._transport, self._sysid, self._compid, wire, mission_type)
