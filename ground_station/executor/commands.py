"""Commands to the fleet as a whole, each one quiet about its failures (an event, a log line,
never an exception): hold, return to launch, wait until landed, back into the setpoint
mode after a slip, a vehicle regained after a broken chain taken back under control, and
the background tasks that do them."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence
from typing import Any

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.prepare import at_station, takeoff_plan
from ground_station.links import LandedState, LinkError
from skyrelay.clock import Clock

MAX_MODE_RECOVERIES = 5  # per vehicle: asked back into its setpoint mode at most this often
Emit = Callable[..., None]  # emit(kind, **details)


class FleetCommands:
    def __init__(
        self,
        vehicles: Sequence[FleetVehicle],
        clock: Clock,
        *,
        heartbeat_timeout_s: float,
        emit: Emit,
        log: logging.Logger,
    ) -> None:
        self.vehicles = vehicles
        self.clock = clock
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._emit = emit
        self.log = log
        self._background: set[asyncio.Task[None]] = set()

    async def close(self) -> None:
        """Cancel what still runs in the background (RTL retries to lost vehicles, ...)."""
        for task in list(self._background):
            task.cancel()
        await asyncio.gather(*self._background, return_exceptions=True)

    def spawn(self, coro: Any) -> None:
        task = asyncio.create_task(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    def heard(self, vehicles: Sequence[FleetVehicle], what: str) -> list[FleetVehicle]:
        """The vehicles still heard; a command to the others could only time out (their own
        failsafes decide), so it is not sent, and that is said."""
        heard = []
        for v in vehicles:
            age = v.latest().heartbeat_age_s
            if age is not None and age <= self.heartbeat_timeout_s:
                heard.append(v)
            else:
                self._emit("command_failed", sysid=v.sysid, uav_id=v.uav_id, command=what,
                           reason="not heard: its own failsafe decides")  # fmt: skip
        return heard

    async def hold_all(self, vehicles: Sequence[FleetVehicle]) -> None:
        heard = self.heard(vehicles, "hold")
        await asyncio.gather(*(self.quietly(v, "hold", v.link.hold()) for v in heard))

    async def rtl_all(
        self, vehicles: Sequence[FleetVehicle], *, wait_landed_s: float | None = None
    ) -> None:
        """RTL every vehicle still heard; with ``wait_landed_s`` (wall), until each has
        landed, disarmed or fallen silent."""
        heard = self.heard(vehicles, "rtl")
        await asyncio.gather(*(self.quietly(v, "rtl", v.link.rtl()) for v in heard))
        if wait_landed_s is None:
            return
        limit = self.heartbeat_timeout_s

        def landed_or_gone(t: Any) -> bool:
            gone = t.heartbeat_age_s is None or t.heartbeat_age_s > limit
            return gone or not t.armed or t.landed_state is LandedState.ON_GROUND

        await asyncio.gather(
            *(
                self.quietly(
                    v,
                    "wait landed",
                    v.link.wait_until(landed_or_gone, timeout_s=wait_landed_s, what="landed"),
                )
                for v in heard
            )
        )

    async def quietly(self, v: FleetVehicle, what: str, action: Any) -> None:
        try:
            await action
        except (LinkError, ValueError) as exc:
            self.log.warning("%s: %s failed: %s", v.label, what, exc)
            self._emit("command_failed", sysid=v.sysid, uav_id=v.uav_id, command=what,
                       reason=str(exc))  # fmt: skip
        else:
            self._emit("vehicle_command", sysid=v.sysid, uav_id=v.uav_id, command=what)

    def recover_modes(self) -> None:
        """Ask each slipped vehicle back into its setpoint mode (one request at a time)."""
        for v in self.vehicles:
            if v.lost or not v.mode_watch.slipped or v.mode_watch.recovering:
                continue
            attempts = v.mode_watch.recoveries
            if attempts >= MAX_MODE_RECOVERIES:
                continue
            v.mode_watch.recoveries = attempts + 1
            v.mode_watch.recovering = True
            self.spawn(self._recover(v))

    async def _recover(self, v: FleetVehicle) -> None:
        mode = v.mode_watch.control_mode
        assert mode is not None  # only a vehicle with a control mode can slip out of it
        slipped_to = v.latest().mode
        try:
            await v.link.set_mode(mode)
        except (LinkError, ValueError) as exc:
            self.log.warning("%s: back to %s failed: %s", v.label, mode, exc)
        else:
            self._emit("mode_recovered", sysid=v.sysid, uav_id=v.uav_id, mode=mode,
                       slipped_to=slipped_to)  # fmt: skip
        finally:
            v.mode_watch.recovering = False

    def regain(self, v: FleetVehicle, *, base_z_m: float, timeout_s: float) -> None:
        """Take ``v``, heard again after it was cut off, back under control in the
        background: from a hold, RTL or LAND back into its setpoint mode (the executor
        streams a hold-here setpoint meanwhile, which PX4's OFFBOARD needs); landed
        (its failsafe's RTL ended), armed and taken off again up to its hover station over
        its home. ``v.regain.active`` stays set until it is done; on failure
        ``v.regain.failed`` says why. ``timeout_s`` in mission seconds."""
        v.regain.active = True
        v.regain.failed = None
        self.spawn(self._regain(v, base_z_m, timeout_s))

    async def _regain(self, v: FleetVehicle, base_z_m: float, timeout_s: float) -> None:
        snap = v.latest()
        mode = v.mode_watch.control_mode
        wall_s = self.clock.loop_s(timeout_s)
        try:
            if not snap.armed or snap.landed_state is LandedState.ON_GROUND:
                alt_m = takeoff_plan(v, base_z_m)
                v.regain.taking_off = True  # no setpoint from the executor meanwhile
                try:
                    snap = await v.link.start_offboard_control(alt_m, timeout_s=wall_s)
                finally:
                    v.regain.taking_off = False
                v.mode_watch.control_mode = snap.mode
                v.regain.relaunch = True  # the executor lifts it to its station now
                deadline = self.clock.now() + timeout_s
                while not at_station(v):
                    if self.clock.now() > deadline:
                        raise TimeoutError("did not climb back to its station")
                    await self.clock.sleep(0.5)
            elif mode and snap.mode != mode:
                await v.link.set_mode(mode)
        except (LinkError, ValueError, TimeoutError) as exc:
            self.log.warning("%s: not back under control: %s", v.label, exc)
            v.regain.failed = f"not back under control after it was regained: {exc}"
        else:
            after = v.latest()
            self._emit("control_regained", sysid=v.sysid, uav_id=v.uav_id, mode=after.mode,
                       relaunched=bool(v.regain.relaunch))  # fmt: skip
            v.regain.active = False
        finally:
            v.regain.relaunch = False

    def lose(self, v: FleetVehicle, reason: str, *, send_home: bool = True) -> None:
        """Mark ``v`` lost (if not yet), say so, and send it home if it may still hear us."""
        v.lost, v.lost_reason = True, reason
        self.log.warning("%s lost: %s", v.label, reason)
        self._emit("vehicle_lost", sysid=v.sysid, uav_id=v.uav_id or None, reason=reason)
        if send_home and v.airborne:
            # it may still hear us (a one-way radio failure): out of the mission, go home
            self.spawn(self.quietly(v, "rtl", v.link.rtl()))
