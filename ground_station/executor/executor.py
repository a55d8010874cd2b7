"""MissionExecutor: the planner's deployment step function, flown live from telemetry.

The same ``planner.deployment.step`` as the offline simulator; only the source of the
observations (MAVLink telemetry, see :mod:`observe`) and the sink of the commands
(global position setpoints, see :mod:`setpoints`) differ. A mission goes:

1. **prepare**: every vehicle reports a position and a home; the mission frame is
   anchored (the mission's own origin, else the first vehicle's HOME_POSITION taken as
   the base station); the vehicles get their planner numbers (:func:`assign_uav_ids`)
   and climb, each above its own home, to the base station's altitude: the planner's
   UAVs start hovering at the base. A vehicle that cannot take off is lost from the
   start; the others fly.
2. **fly**: every ``control_period_s`` of mission time, observe -> step -> setpoints.
   The step runs in a worker thread so that the link's setpoint re-sending, heartbeats
   and telemetry go on while a PSO search computes. 12.5 Hz: a quarter above the 10 Hz
   every airborne vehicle must get, and the links re-send the latest setpoint 0.1 s
   after the last one if a step is late, so the stream never drops below 10 Hz.
3. **finish**: chain complete -> after ``settle_s`` the relays switch to their hold mode
   (LOITER, AUTO.LOITER) and keep station, spares return to launch; mission failed ->
   every vehicle returns to launch. The result is a ``planner.offline.SimulationResult``
   built from telemetry (:mod:`live_result`).

Operator controls (MQTT ``command`` topic, SIGINT) arrive through :meth:`control`:
``pause`` holds every vehicle where it is and freezes the planner's clock, ``resume``
goes on, ``abort`` holds every vehicle at once and ends the mission there, ``rtl``
sends the fleet home and ends it, SIGINT (``interrupt``) sends the fleet home and waits
until it has landed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from ground_station.executor.clock import Clock
from ground_station.executor.events import live_event, planner_event
from ground_station.executor.fleet import FleetVehicle, assign_uav_ids, wait_positions
from ground_station.executor.live_result import LiveRecorder
from ground_station.executor.observe import ObserveParams, observe
from ground_station.executor.setpoints import GlobalSetpoint, Target, carrot, stations, to_global
from ground_station.links import AltitudeFrame, HomePosition, LandedState, LinkError
from planner import GeoOrigin, Mission, geodetic_to_mission, mission_to_geodetic
from planner.deployment import WATCHDOG_WINDOW_S, config_from_mission, initial_state, step
from planner.deployment_config import run_search
from planner.deployment_types import (
    Command,
    DeploymentConfig,
    DeploymentState,
    Event,
    EventKind,
    Leg,
    Observation,
    Phase,
    SearchFn,
    Status,
)
from planner.geo import LocalFrame
from planner.offline import SimulationResult

# Take-off goes to this height above home (or less), the climb to the base station's
# altitude is flown on setpoints: ArduPilot's NAV_TAKEOFF takes no setpoints until done.
TAKEOFF_M = 3.0
MIN_TAKEOFF_M = 2.0  # a vehicle whose home is at the base altitude still leaves the ground
CLIMB_TOLERANCE_M = 1.0  # at the base altitude: within this of its station
# What the executor needs, in simulated Hz (0 stops a stream): positions at 10 Hz, the
# rest slowly, and nothing it never reads. Less telemetry is less radio time in the field
# and less work per second at a high speedup.
STREAM_RATES_HZ: dict[str, float] = {
    "GLOBAL_POSITION_INT": 10.0,
    "SYS_STATUS": 1.0,
    "GPS_RAW_INT": 1.0,
    "EXTENDED_SYS_STATE": 2.0,
    "ATTITUDE": 1.0,
    "VFR_HUD": 1.0,
    "BATTERY_STATUS": 0.5,
    "LOCAL_POSITION_NED": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
    "POSITION_TARGET_GLOBAL_INT": 0.0,
    "MISSION_CURRENT": 0.0,
}
LATE_WALL_S = 0.05  # a control step this late (wall time) judges no vehicle lost
MAX_MODE_RECOVERIES = 5  # per vehicle: asked back into its setpoint mode at most this often


class Control(StrEnum):
    ABORT = "abort"
    PAUSE = "pause"
    RESUME = "resume"
    RTL = "rtl"
    INTERRUPT = "interrupt"  # SIGINT: home, then exit


class ExecutorError(Exception):
    """A runtime fault before or outside the mission logic (no vehicle could take off, ...)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class ExecutorParams:
    """Timings in simulated seconds (mission time)."""

    control_period_s: float = 0.08
    # the links re-send the latest setpoint this long after the last one: only when a step
    # is late (the 10 Hz floor), never on top of steps that come on time
    resend_period_s: float = 0.1
    heartbeat_timeout_s: float = 5.0
    mode_grace_s: float = 5.0
    settle_s: float = 30.0  # at most, after the chain is complete (see _settled)
    settle_tolerance_m: float = 0.5
    ready_timeout_s: float = 60.0  # position and home known
    takeoff_timeout_s: float = 300.0
    landing_timeout_s: float = 900.0  # after SIGINT's RTL
    carrot_lead_s: float = 0.1

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value}")
        if self.control_period_s > 0.1:
            raise ValueError(
                f"control_period_s must be at most 0.1 s (10 Hz), got {self.control_period_s}"
            )


@dataclass(frozen=True, slots=True)
class StepView:
    """What a progress display or the MQTT glue sees after each step."""

    time_s: float
    state: DeploymentState
    vehicles: tuple[FleetVehicle, ...]
    paused: bool


@dataclass(frozen=True, slots=True)
class Outcome:
    """How the mission ended: ``status`` complete / failed / aborted / rtl / interrupted."""

    status: str
    reason: str
    exit_code: int
    result: SimulationResult | None = None


class ExecutorListener(Protocol):
    def on_event(self, payload: dict[str, Any]) -> None: ...

    def on_step(self, view: StepView) -> None: ...


class _NoListener:
    def on_event(self, payload: dict[str, Any]) -> None:
        pass

    def on_step(self, view: StepView) -> None:
        pass


def origin_for(mission: Mission, home: HomePosition | None) -> GeoOrigin:
    """The mission's own origin, else the one that puts ``home`` at the base station."""
    if mission.origin is not None:
        return mission.origin
    if home is None:
        raise ExecutorError("the mission has no geodetic origin and no vehicle reported a home")
    bx, by = float(mission.base_m[0]), float(mission.base_m[1])
    alt_m = home.alt_amsl_m - mission.terrain.height_at_point(bx, by)
    origin = GeoOrigin(home.lat_deg, home.lon_deg, alt_m)
    # the origin is where (-bx, -by) from home lands, but tangent planes at two points
    # kilometres apart disagree by metres: move the guess until home maps onto the base
    for _ in range(6):
        x, y, _ = geodetic_to_mission(home.lat_deg, home.lon_deg, home.alt_amsl_m, origin)
        ex, ey = bx - float(x), by - float(y)
        if math.hypot(ex, ey) < 1e-4:
            break
        lat, lon, _ = mission_to_geodetic(-ex, -ey, 0.0, origin)
        origin = GeoOrigin(float(lat), float(lon), alt_m)
    return origin


@dataclass(slots=True)
class _Pause:
    since_s: float | None = None
    total_s: float = 0.0


@dataclass(slots=True)
class _Run:
    state: DeploymentState
    recorder: LiveRecorder
    pause: _Pause = field(default_factory=_Pause)
    settle_until_s: float | None = None
    outage_since_s: float | None = None  # every vehicle silent: the clock stops as in a pause


class MissionExecutor:
    """Fly ``mission`` with ``vehicles`` (one FleetVehicle per system id, uav.count of them)."""

    def __init__(
        self,
        mission: Mission,
        vehicles: Sequence[FleetVehicle],
        clock: Clock,
        *,
        params: ExecutorParams | None = None,
        listener: ExecutorListener | None = None,
        search: SearchFn | None = None,
        logger: logging.Logger | None = None,
    ) -> None:
        self.mission = mission
        self.vehicles = list(vehicles)
        self.clock = clock
        self.params = params or ExecutorParams()
        self.listener: ExecutorListener = listener or _NoListener()
        self.log = logger or logging.getLogger(__name__)
        self.config: DeploymentConfig = config_from_mission(mission, search=search)
        self.origin: GeoOrigin | None = None
        self.frame: LocalFrame | None = None
        self._observe = ObserveParams(
            heartbeat_timeout_s=self.params.heartbeat_timeout_s,
            mode_grace_s=self.params.mode_grace_s,
            speedup=clock.speedup,
        )
        self._controls: deque[Control] = deque()
        self._stop_requested = asyncio.Event()
        self._t0: float | None = None
        self._run: _Run | None = None
        self._background: set[asyncio.Task[None]] = set()
        self._by_uav: dict[int, FleetVehicle] = {}
        self._stations: dict[int, np.ndarray] = {}
        self._stations_key: tuple[object, ...] = ()

    # --- the operator's side ------------------------------------------------------------------
    def control(self, command: Control | str) -> None:
        """Queue an operator command (from the event loop's thread)."""
        cmd = Control(command)
        self._controls.append(cmd)
        self._emit("command", command=cmd.value)
        if cmd in (Control.ABORT, Control.RTL, Control.INTERRUPT):
            self._stop_requested.set()

    def mission_time(self) -> float:
        """Simulated seconds since the deployment started (pauses excluded); 0 before."""
        if self._t0 is None:
            return 0.0
        now = self.clock.now()
        run = self._run
        pause = run.pause if run is not None else _Pause()
        paused = pause.total_s + (now - pause.since_s if pause.since_s is not None else 0.0)
        if run is not None and run.outage_since_s is not None:
            paused += now - run.outage_since_s
        return now - self._t0 - paused

    @property
    def sysid_of(self) -> dict[int, int]:
        return {v.uav_id: v.sysid for v in self.vehicles if v.uav_id}

    def _emit(self, kind: str, **details: Any) -> None:
        self.listener.on_event(live_event(kind, self.mission_time(), **details))

    # --- the whole mission --------------------------------------------------------------------
    async def run(self) -> Outcome:
        """Prepare, take off, fly, finish; SIGINT during the takeoff brings everyone home."""
        try:
            prep = asyncio.create_task(self.prepare(), name="prepare fleet")
            stop = asyncio.create_task(self._stop_requested.wait(), name="stop request")
            try:
                await asyncio.wait({prep, stop}, return_when=asyncio.FIRST_COMPLETED)
            finally:
                stop.cancel()
            if not prep.done():
                prep.cancel()
                with contextlib.suppress(asyncio.CancelledError, ExecutorError):
                    await prep
                await self._rtl_all(self._armed(), wait_landed=True)
                return Outcome("interrupted", "stopped by the operator before take-off", 1)
            prep.result()
            return await self._fly()
        finally:
            for task in list(self._background):
                task.cancel()
            await asyncio.gather(*self._background, return_exceptions=True)

    async def prepare(self) -> None:
        """Positions and homes, the origin, planner numbers, then every vehicle airborne."""
        p = self.params
        failed = await wait_positions(self.vehicles, timeout_s=self._wall(p.ready_timeout_s))
        for v in self.vehicles:
            if v.sysid in failed:
                self._lose(v, f"no position or home: {failed[v.sysid]}", send_home=False)
        homes = {v.sysid: v.latest().home for v in self.vehicles if not v.lost}
        first = next((homes[s] for s in sorted(homes) if homes[s] is not None), None)
        self.origin = origin_for(self.mission, first)
        self.frame = LocalFrame(self.origin)
        for v in self.vehicles:
            home = homes.get(v.sysid)
            if home is not None:
                x, y, z = geodetic_to_mission(
                    home.lat_deg, home.lon_deg, home.alt_amsl_m, self.origin
                )
                v.home_m = np.array([float(x), float(y), float(z)])
        assign_uav_ids(self.vehicles, self.config.base_m, self.config.target_m)
        self._by_uav = {v.uav_id: v for v in self.vehicles}
        self._emit(
            "fleet",
            origin={"lat_deg": self.origin.lat_deg, "lon_deg": self.origin.lon_deg,
                    "alt_m": self.origin.alt_m},
            vehicles=[{"sysid": v.sysid, "uav_id": v.uav_id, "endpoint": v.endpoint,
                       "lost": v.lost} for v in self.vehicles],
        )  # fmt: skip
        # the first PSO search loads the compiled kernel (a few hundred ms): do it now,
        # on the ground, not in flight where it would hold up the setpoint stream
        base = self.config.base_m
        await asyncio.gather(
            asyncio.to_thread(run_search, self.config, 0, 0, base, base),
            *(self._configure_streams(v) for v in self.vehicles if not v.lost),
        )
        await self._take_off([v for v in self.vehicles if not v.lost])
        if not any(v.airborne for v in self.vehicles):
            raise ExecutorError("no vehicle got airborne: " + "; ".join(
                f"sysid {v.sysid}: {v.lost_reason}" for v in self.vehicles))  # fmt: skip
        await self._climb()

    async def _climb(self) -> None:
        """Station setpoints at the control rate until every vehicle is at its station."""
        assert self.frame is not None
        p = self.params
        deadline = self.clock.now() + p.takeoff_timeout_s
        while True:
            _, losses, _ = observe(self.vehicles, self.frame, self.clock.now(), self._observe)
            for loss in losses:
                self._lost_event(loss.vehicle, loss.reason)
            self._recover_modes()
            climbing = [v for v in self._flying() if not self._at_station(v)]
            if not climbing:
                return
            if self.clock.now() > deadline:
                for v in climbing:
                    self._lose(v, "did not reach the base station's altitude", send_home=True)
                return
            await self._send([Target(v.sysid, v.station_m) for v in self._flying()
                              if v.station_m is not None])  # fmt: skip
            await self.clock.sleep(p.control_period_s)

    @staticmethod
    def _at_station(v: FleetVehicle) -> bool:
        here, station = v.extra.get("position_m"), v.station_m
        if here is None or station is None:
            return False
        return bool(np.all(np.abs(here - station) <= CLIMB_TOLERANCE_M))

    async def _configure_streams(self, v: FleetVehicle) -> None:
        """STREAM_RATES_HZ on one vehicle; a stream it refuses stays as it was."""
        for name, rate_hz in STREAM_RATES_HZ.items():
            try:
                await v.link.set_message_interval(name, rate_hz)
            except (LinkError, ValueError) as exc:
                self.log.info("%s: stream %s left as it is: %s", v.label, name, exc)

    async def _take_off(self, vehicles: list[FleetVehicle]) -> None:
        base_z = float(self.config.base_m[2])
        timeout = self._wall(self.params.takeoff_timeout_s)

        async def one(v: FleetVehicle) -> None:
            assert v.home_m is not None
            alt_m = min(TAKEOFF_M, max(MIN_TAKEOFF_M, base_z - float(v.home_m[2])))
            v.station_m = np.array([v.home_m[0], v.home_m[1], max(base_z, v.home_m[2] + alt_m)])
            self._emit("takeoff", sysid=v.sysid, uav_id=v.uav_id, alt_rel_m=alt_m,
                       station_m=v.station_m)  # fmt: skip
            snap = await v.link.start_offboard_control(alt_m, timeout_s=timeout)
            v.extra["control_mode"] = snap.mode
            v.last_fix_s = self.clock.now()
            v.airborne = True
            self._emit("airborne", sysid=v.sysid, uav_id=v.uav_id, mode=snap.mode)

        results = await asyncio.gather(*(one(v) for v in vehicles), return_exceptions=True)
        for v, r in zip(vehicles, results, strict=True):
            if isinstance(r, LinkError | ValueError):
                self._lose(v, f"take-off failed: {r}", send_home=False)
                self._spawn(self._quietly(v, "land", v.link.land()))
            elif isinstance(r, BaseException):
                raise r

    # --- flying ---------------------------------------------------------------------------------
    async def _fly(self) -> Outcome:
        p = self.params
        run = self._run = _Run(initial_state(self.config), LiveRecorder(self.mission))
        self._t0 = self.clock.now()
        self._emit("mission_start", uav_count=len(self.vehicles))
        first = True
        next_tick = self.clock.now()
        late_s = 0.0
        while True:
            outcome = await self._handle_controls(run)
            if outcome is not None:
                return outcome
            if run.pause.since_s is None:
                # woken late: our own process stalled, and the news of that time may still
                # wait unread in the sockets; judge no vehicle on it
                judge = late_s / self.clock.speedup <= LATE_WALL_S
                outcome = await self._step(run, first=first, judge=judge)
                first = False
                if outcome is not None:
                    return outcome
            next_tick += p.control_period_s
            now = self.clock.now()
            next_tick = max(next_tick, now)  # fell behind (a slow step): no burst
            await self.clock.sleep_until(next_tick)
            late_s = self.clock.now() - next_tick

    async def _step(self, run: _Run, *, first: bool, judge: bool = True) -> Outcome | None:
        assert self.frame is not None
        now = self.clock.now()
        observations, losses, outage = observe(
            self.vehicles, self.frame, now, self._observe, judge=judge
        )
        if outage is not None:  # every vehicle silent: our link is down, not the fleet
            if run.outage_since_s is None:
                run.outage_since_s = now - outage
                self.log.warning("no vehicle heard for %.1f s: link outage", outage)
                self._emit("link_outage", silent_s=outage)
                await self._hold_here()
            return None
        if run.outage_since_s is not None:
            run.pause.total_s += now - run.outage_since_s
            run.outage_since_s = None
            self._emit("link_restored")
        t = self.mission_time()
        for loss in losses:
            self._lost_event(loss.vehicle, loss.reason)
        self._recover_modes()
        dt = 0.0 if first else max(0.0, t - run.state.time_s)
        if first or losses or self._may_search(run.state, observations):
            # a PSO search or path planning: off the loop, so setpoints keep streaming
            state, commands, events = await asyncio.to_thread(step, run.state, observations, dt)
        else:  # a plain step (~0.1 ms): a thread hand-off would cost twice that
            state, commands, events = step(run.state, observations, dt)
        run.state = state
        for e in events:
            self.listener.on_event(planner_event(e, self.sysid_of))
        positions = {o.uav_id: o.position_m for o in observations if o.available}
        run.recorder.record(state, positions, events)
        await self._send(self._targets(state, commands))
        self.listener.on_step(StepView(t, state, tuple(self.vehicles), paused=False))
        return await self._verdict(run, t)

    async def _verdict(self, run: _Run, t: float) -> Outcome | None:
        state = run.state
        if state.status is Status.COMPLETE:
            if run.settle_until_s is None:
                run.settle_until_s = t + self.params.settle_s
            if t < run.settle_until_s and not self._settled(state):
                return None
            return await self._finish(run, "complete", "the chain reaches the destination", 0)
        run.settle_until_s = None
        if state.status is Status.FAILED:
            return await self._finish(run, "failed", state.reason, 1)
        limit = self.mission.simulation.max_time
        if t > limit:
            reason = f"mission time ran out ({limit:g} s, simulation.max_time)"
            self._emit("mission_failed", reason=reason)
            return await self._finish(run, "failed", reason, 1)
        return None

    def _may_search(self, state: DeploymentState, observations: list[Observation]) -> bool:
        """Whether this step may search or plan (slow): a UAV near the end of its leg, a
        watchdog about to trip, nobody flying while the chain is unfinished."""
        cfg = self.config
        reach = 3.0 * cfg.uav.max_speed * self.params.control_period_s + 1.0
        near = max(cfg.deployment.node_tolerance, cfg.deployment.waypoint_tolerance) + reach
        seen = {o.uav_id: o.position_m for o in observations if o.available}
        window = WATCHDOG_WINDOW_S - 3.0 * self.params.control_period_s
        flying = False
        for u in state.uavs:
            if not u.flying:
                continue
            flying = True
            if u.goal_m is None or u.leg is Leg.HOLD:
                return True
            here = seen.get(u.uav_id, u.position_m)
            if float(np.linalg.norm(here - u.goal_m)) < near:
                return True
            if state.time_s - u.watchdog.since_s > window:
                return True
        return not flying and state.status is Status.RUNNING

    def _settled(self, state: DeploymentState) -> bool:
        """Every relay still flying is at its station, nearly still (the report measures it)."""
        tol = self.params.settle_tolerance_m
        for owner in state.node_owner:
            if owner is None:
                continue
            v = self._by_uav.get(owner)
            if v is None or v.lost:
                continue
            here, station = v.extra.get("position_m"), self._stations.get(owner)
            vel = v.latest().velocity_ned_mps
            if here is None or station is None or vel is None:
                return False
            if float(np.linalg.norm(here - station)) > tol or math.hypot(vel[0], vel[1]) > tol:
                return False
        return True

    def _targets(self, state: DeploymentState, commands: tuple[Command, ...]) -> list[Target]:
        lead = self.params.carrot_lead_s
        cfg = self.config
        key = (len(state.nodes_m), state.node_owner)
        if key != self._stations_key:  # the chain changed: work its stations out again
            self._stations_key = key
            self._stations = stations(
                cfg.base_m,
                state.nodes_m,
                state.node_owner,
                comm_range_m=cfg.uav.comm_range,
                agl_band_m=(cfg.uav.min_agl_m, cfg.uav.max_agl_m),
                ground_m=cfg.terrain.height_at_point,
            )
        stale_after = 5 * self.params.control_period_s + 0.5
        now = self.clock.now()
        targets: list[Target] = []
        for cmd in commands:
            v = self._by_uav.get(cmd.uav_id)
            if v is None or v.lost or not v.airborne:
                continue
            u = state.uav(cmd.uav_id)
            here = v.extra.get("position_m")
            if u.phase is Phase.UNASSIGNED:
                assert v.station_m is not None
                targets.append(Target(v.sysid, v.station_m))
            elif cmd.hold:
                targets.append(Target(v.sysid, self._stations.get(cmd.uav_id, cmd.goal_m)))
            elif here is None or now - v.last_fix_s > stale_after:
                targets.append(Target(v.sysid, here if here is not None else cmd.goal_m))
            else:
                c = carrot(here, cmd.velocity_mps, lead)
                targets.append(Target(v.sysid, c.position_m, c.velocity_mps))
        return targets

    async def _send(self, targets: list[Target]) -> None:
        """Setpoints to the links, holds included: the executor's schedule is absolute
        (``next_tick += period``), a link's re-send timer starts from its last send, so
        under load only the executor keeps the 12.5 Hz."""
        assert self.frame is not None
        by_sysid = {v.sysid: v for v in self.vehicles}
        for sp in to_global(targets, self.frame):
            v = by_sysid[sp.sysid]
            try:
                await self._goto(v, sp)
            except (LinkError, ValueError) as exc:
                self.log.warning("%s: setpoint not sent: %s", v.label, exc)

    @staticmethod
    async def _goto(v: FleetVehicle, sp: GlobalSetpoint) -> None:
        await v.link.goto_global(
            sp.lat_deg, sp.lon_deg, sp.alt_amsl_m,
            frame=AltitudeFrame.AMSL, velocity_ned_mps=sp.velocity_ned_mps,
        )  # fmt: skip
        v.setpoints += 1

    async def _hold_here(self) -> None:
        """Every airborne vehicle: a position setpoint where it was last seen (no feed-forward)."""
        targets = [
            Target(v.sysid, v.extra["position_m"])
            for v in self.vehicles
            if v.airborne and not v.lost and v.extra.get("position_m") is not None
        ]
        await self._send(targets)

    # --- operator controls --------------------------------------------------------------------
    async def _handle_controls(self, run: _Run) -> Outcome | None:
        while self._controls:
            cmd = self._controls.popleft()
            now = self.clock.now()
            if cmd is Control.PAUSE and run.pause.since_s is None:
                await self._hold_here()
                run.pause.since_s = now
                self._emit("paused")
            elif cmd is Control.RESUME and run.pause.since_s is not None:
                run.pause.total_s += now - run.pause.since_s
                run.pause.since_s = None
                self._emit("resumed")
            elif cmd is Control.ABORT:
                await self._hold_here()
                self._emit("aborted", reason="abort command: every vehicle holds where it is")
                return await self._finish(run, "aborted", "aborted by the operator", 1, hold=True)
            elif cmd in (Control.RTL, Control.INTERRUPT):
                why = "rtl command" if cmd is Control.RTL else "interrupted (SIGINT)"
                self._emit("fleet_rtl", reason=why)
                status = "rtl" if cmd is Control.RTL else "interrupted"
                reason = f"{why}: the fleet returned to launch"
                landed = cmd is Control.INTERRUPT
                return await self._finish(run, status, reason, 1, wait_landed=landed)
        return None

    # --- the end --------------------------------------------------------------------------------
    async def _finish(
        self,
        run: _Run,
        status: str,
        reason: str,
        code: int,
        *,
        hold: bool = False,
        wait_landed: bool = False,
    ) -> Outcome:
        """The result, then the fleet: a complete chain keeps station (spares go home),
        ``hold`` keeps everyone where they are, anything else sends everyone home."""
        if status != "complete" and run.state.status is not Status.FAILED:
            # an end the planner did not decide: recorded like its own, for report.json
            event = Event.make(self.mission_time(), EventKind.MISSION_FAILED, None, reason=reason)
            run.recorder.events.append(event)
        result = self._result(run)
        self._emit("mission_end", status=status, reason=reason, exit_code=code)
        flying = self._flying()
        if status == "complete" or hold:
            relays = {o for o in run.state.node_owner if o is not None} if not hold else None
            keep = [v for v in flying if relays is None or v.uav_id in relays]
            home = [v for v in flying if v not in keep]
            await asyncio.gather(self._hold_all(keep), self._rtl_all(home, wait_landed=False))
        else:
            await self._rtl_all(flying, wait_landed=wait_landed)
        return Outcome(status, reason, code, result)

    def _result(self, run: _Run) -> SimulationResult:
        actual = {
            v.uav_id: v.extra["position_m"]
            for v in self.vehicles
            if not v.lost and v.extra.get("position_m") is not None
        }
        return run.recorder.result(run.state, actual)

    def _flying(self) -> list[FleetVehicle]:
        return [v for v in self.vehicles if v.airborne and not v.lost]

    def _armed(self) -> list[FleetVehicle]:
        return [v for v in self.vehicles if not v.lost and v.latest().armed]

    def _heard(self, vehicles: list[FleetVehicle], what: str) -> list[FleetVehicle]:
        """The vehicles still heard; a command to the others could only time out (their own
        failsafes decide), so it is not sent, and that is said."""
        limit = self.params.heartbeat_timeout_s
        heard = []
        for v in vehicles:
            age = v.latest().heartbeat_age_s
            if age is not None and age <= limit:
                heard.append(v)
            else:
                self._emit("command_failed", sysid=v.sysid, uav_id=v.uav_id, command=what,
                           reason="not heard: its own failsafe decides")  # fmt: skip
        return heard

    async def _hold_all(self, vehicles: list[FleetVehicle]) -> None:
        heard = self._heard(vehicles, "hold")
        await asyncio.gather(*(self._quietly(v, "hold", v.link.hold()) for v in heard))

    async def _rtl_all(self, vehicles: list[FleetVehicle], *, wait_landed: bool) -> None:
        heard = self._heard(vehicles, "rtl")
        await asyncio.gather(*(self._quietly(v, "rtl", v.link.rtl()) for v in heard))
        if not wait_landed:
            return
        timeout = self._wall(self.params.landing_timeout_s)
        limit = self.params.heartbeat_timeout_s

        def landed_or_gone(t: Any) -> bool:
            gone = t.heartbeat_age_s is None or t.heartbeat_age_s > limit
            return gone or not t.armed or t.landed_state is LandedState.ON_GROUND

        await asyncio.gather(
            *(
                self._quietly(
                    v,
                    "wait landed",
                    v.link.wait_until(landed_or_gone, timeout_s=timeout, what="landed"),
                )
                for v in heard
            )
        )

    async def _quietly(self, v: FleetVehicle, what: str, action: Any) -> None:
        try:
            await action
        except (LinkError, ValueError) as exc:
            self.log.warning("%s: %s failed: %s", v.label, what, exc)
            self._emit("command_failed", sysid=v.sysid, uav_id=v.uav_id, command=what,
                       reason=str(exc))  # fmt: skip
        else:
            self._emit("vehicle_command", sysid=v.sysid, uav_id=v.uav_id, command=what)

    # --- mode slips and losses ----------------------------------------------------------------
    def _recover_modes(self) -> None:
        """Ask each slipped vehicle back into its setpoint mode (one request at a time)."""
        for v in self.vehicles:
            if v.lost or not v.extra.get("slipped") or v.extra.get("recovering"):
                continue
            attempts = v.extra.get("recoveries", 0)
            if attempts >= MAX_MODE_RECOVERIES:
                continue
            v.extra["recoveries"] = attempts + 1
            v.extra["recovering"] = True
            self._spawn(self._recover(v))

    async def _recover(self, v: FleetVehicle) -> None:
        mode = v.extra["control_mode"]
        slipped_to = v.latest().mode
        try:
            await v.link.set_mode(mode)
        except (LinkError, ValueError) as exc:
            self.log.warning("%s: back to %s failed: %s", v.label, mode, exc)
        else:
            self._emit("mode_recovered", sysid=v.sysid, uav_id=v.uav_id, mode=mode,
                       slipped_to=slipped_to)  # fmt: skip
        finally:
            v.extra["recovering"] = False

    def _lose(self, v: FleetVehicle, reason: str, *, send_home: bool) -> None:
        v.lost, v.lost_reason = True, reason
        self._lost_event(v, reason, send_home=send_home)

    def _lost_event(self, v: FleetVehicle, reason: str, *, send_home: bool = True) -> None:
        self.log.warning("%s lost: %s", v.label, reason)
        self._emit("vehicle_lost", sysid=v.sysid, uav_id=v.uav_id or None, reason=reason)
        if send_home and v.airborne:
            # it may still hear us (a one-way radio failure): out of the mission, go home
            self._spawn(self._quietly(v, "rtl", v.link.rtl()))

    def _spawn(self, coro: Any) -> None:
        task = asyncio.create_task(coro)
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    def _wall(self, sim_s: float) -> float:
        return sim_s / self.clock.speedup
