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
   The step runs inline (~0.1 ms); a PSO search it needs comes back as a
   ``SearchRequest`` that runs in a worker thread and is fed back, so that the links'
   setpoint re-sending, heartbeats and telemetry go on meanwhile. 12.5 Hz: a quarter above the 10 Hz
   every airborne vehicle must get, and the links re-send the latest setpoint 0.1 s
   after the last one if a step is late. Every vehicle silent at once is an outage of
   our own link: the mission clock stops, nobody is given up (:mod:`observe`).
3. **finish**: chain complete -> once the relays have settled at their stations (at most
   ``settle_s``) they hold there in a mode that needs no pilot (PX4 AUTO.LOITER; ArduCopter
   GUIDED at its station, since its LOITER sinks without RC) and keep station,
   spares return to launch; mission failed -> every vehicle still heard returns to
   launch. The result is a ``planner.offline.SimulationResult`` built from telemetry
   (:mod:`live_result`), whatever the end.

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
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ground_station.executor.chain_watch import ChainWatch
from ground_station.executor.commands import FleetCommands
from ground_station.executor.events import live_event, planner_event
from ground_station.executor.fleet import FleetVehicle, assign_uav_ids, wait_positions
from ground_station.executor.live_result import LiveRecorder
from ground_station.executor.observe import ObserveParams, observe, outage_s
from ground_station.executor.prepare import (
    ask_for_telemetry,
    at_station,
    origin_for,
    place_homes,
    read_speed_limits,
    takeoff_plan,
)
from ground_station.executor.setpoints import (
    GlobalSetpoint,
    Target,
    stations,
    to_global,
    within_limits,
)
from ground_station.executor.steering import regain_targets, settled, targets_for
from ground_station.executor.types import (
    Control,
    ExecutorError,
    ExecutorListener,
    ExecutorParams,
    NoListener,
    Outcome,
    StepView,
)
from ground_station.links import AltitudeFrame, LinkError
from planner import (
    Command,
    DeploymentConfig,
    DeploymentState,
    Event,
    EventKind,
    GeoOrigin,
    LinkModel,
    LocalFrame,
    Mission,
    Observation,
    SearchAnswer,
    SearchFn,
    SearchRequest,
    SimulationResult,
    Status,
    answer_search,
    config_from_mission,
    initial_state,
    run_search,
    step,
    step_or_search,
)
from skyrelay.clock import Clock

LATE_WALL_S = 0.05  # a control step this late (wall time) judges no vehicle lost
KEEP_RESPONSE_S = 0.1  # a vehicle's reaction to a new setpoint, in range keeping's lag
__all__ = ["LATE_WALL_S", "MissionExecutor", "origin_for"]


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
    judge_from_s: float | None = None  # after an outage: silence counts only from its end
    linger_until_s: float | None = None  # --linger: the complete chain on station until then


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
        self.listener: ExecutorListener = listener or NoListener()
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
        self.fleet = FleetCommands(
            self.vehicles, clock, heartbeat_timeout_s=self.params.heartbeat_timeout_s,
            emit=self._emit, log=self.log,
        )  # fmt: skip
        self._by_uav: dict[int, FleetVehicle] = {}
        self._not_finite: set[int] = set()  # sysids whose target was replaced by a hold
        self._stations: dict[int, np.ndarray] = {}
        self._stations_key: tuple[object, ...] = ()
        self.link_model = LinkModel.from_mission(mission)
        self._keep_m = self.link_model.reach_m - self.params.keep_margin_m
        self.chain = ChainWatch(
            self.vehicles, self.fleet, model=self.link_model, base_m=self.config.base_m,
            params=self.params, clock=clock, emit=self._emit,
        )  # fmt: skip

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
                await self.fleet.rtl_all(self._armed(), wait_landed_s=self._landing_wall_s())
                return Outcome("interrupted", "stopped by the operator before take-off", 1)
            prep.result()
            return await self._fly()
        finally:
            await self.fleet.close()

    async def _ask(self, v: FleetVehicle) -> None:
        """One vehicle's telemetry streams, then its speed limits: a slow vehicle holds up
        no other's reads."""
        await ask_for_telemetry(v, self.log)
        await read_speed_limits(v, self.log)

    async def prepare(self) -> None:
        """Positions and homes, the origin, planner numbers, then every vehicle airborne."""
        p = self.params
        await asyncio.gather(*(self._ask(v) for v in self.vehicles))
        failed = await wait_positions(self.vehicles, timeout_s=self._wall(p.ready_timeout_s))
        for v in self.vehicles:
            if v.sysid in failed:
                self.fleet.lose(v, f"no position or home: {failed[v.sysid]}", send_home=False)
        homes = {v.sysid: v.latest().home for v in self.vehicles if not v.lost}
        first = next((homes[s] for s in sorted(homes) if homes[s] is not None), None)
        self.origin = origin_for(self.mission, first)
        self.frame = LocalFrame(self.origin)
        place_homes(self.vehicles, self.origin)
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
        await asyncio.to_thread(run_search, self.config, 0, 0, base, base)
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
                self.fleet.lose(loss.vehicle, loss.reason)
            self.fleet.recover_modes()
            climbing = [v for v in self._flying() if not at_station(v)]
            if not climbing:
                return
            if self.clock.now() > deadline:
                for v in climbing:
                    self.fleet.lose(v, "did not reach the base station's altitude")
                return
            await self._send([Target(v.sysid, v.station_m) for v in self._flying()
                              if v.station_m is not None])  # fmt: skip
            await self.clock.sleep(p.control_period_s)

    async def _take_off(self, vehicles: list[FleetVehicle]) -> None:
        base_z = float(self.config.base_m[2])
        timeout = self._wall(self.params.takeoff_timeout_s)

        async def one(v: FleetVehicle) -> None:
            alt_m = takeoff_plan(v, base_z)
            self._emit("takeoff", sysid=v.sysid, uav_id=v.uav_id, alt_rel_m=alt_m,
                       station_m=v.station_m)  # fmt: skip
            snap = await v.link.start_offboard_control(alt_m, timeout_s=timeout)
            v.mode_watch.control_mode = snap.mode
            v.last_fix_s = self.clock.now()
            v.airborne = True
            self._emit("airborne", sysid=v.sysid, uav_id=v.uav_id, mode=snap.mode)

        results = await asyncio.gather(*(one(v) for v in vehicles), return_exceptions=True)
        for v, r in zip(vehicles, results, strict=True):
            if isinstance(r, LinkError | ValueError):
                self.fleet.lose(v, f"take-off failed: {r}", send_home=False)
                self.fleet.spawn(self.fleet.quietly(v, "land", v.link.land()))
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
                judge = self.clock.loop_s(late_s) <= LATE_WALL_S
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
        # Out of an outage the vehicles are heard again one by one (a lossy radio takes a
        # while to bring each one's news): none is judged on its silence during the outage,
        # each gets a heartbeat timeout from its end. An outage that ends with nobody heard
        # (longer than outage_timeout_s) is judged at once, as before.
        live = [v.latest() for v in self.vehicles if not v.lost]
        restored = run.outage_since_s is not None and outage_s(live, self._observe) is None
        recovering = restored or (run.judge_from_s is not None and now < run.judge_from_s)
        observations, losses, outage = observe(
            self.vehicles, self.frame, now, self._observe, judge=judge and not recovering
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
            if restored:
                run.judge_from_s = now + self._observe.heartbeat_timeout_s
                self._emit("link_restored")
        t = self.mission_time()
        self.chain.losses(losses, observations)  # lost, or only cut off beyond a break
        self.chain.watch(observations)  # the cut-off ones heard again, or given up
        self.fleet.recover_modes()
        dt = 0.0 if first else max(0.0, t - run.state.time_s)
        if first or losses:  # the first dispatch, re-planned routes: off the loop at once
            state, commands, events = await asyncio.to_thread(step, run.state, observations, dt)
        else:
            state, commands, events = await self._plan_step(run.state, observations, dt)
        run.state = state
        for e in events:
            self.listener.on_event(planner_event(e, self.sysid_of))
        positions = {o.uav_id: o.position_m for o in observations if o.available}
        run.recorder.record(state, positions, events)
        await self._send(self._targets(state, commands))
        self.listener.on_step(StepView(t, state, tuple(self.vehicles), paused=False))
        return await self._verdict(run, t)

    async def _plan_step(
        self, state: DeploymentState, observations: list[Observation], dt: float
    ) -> tuple[DeploymentState, tuple[Command, ...], tuple[Event, ...]]:
        """The planner's step inline (~0.1 ms), each PSO search it asks for run in a worker
        thread and fed back, so that setpoints keep streaming meanwhile."""
        answers: dict[tuple[int, int], SearchAnswer] = {}
        while True:
            result = step_or_search(state, observations, dt, answers)
            if not isinstance(result, SearchRequest):
                return result
            answers[result.key] = await asyncio.to_thread(answer_search, self.config, result)

    async def _verdict(self, run: _Run, t: float) -> Outcome | None:
        state = run.state
        p = self.params
        if state.status is Status.COMPLETE:
            if run.settle_until_s is None:
                run.settle_until_s = t + p.settle_s
            if t < run.settle_until_s and not settled(
                state, self._by_uav, self._stations, p.settle_tolerance_m
            ):
                return None
            if p.linger_s > 0 and run.linger_until_s is None:
                run.linger_until_s = t + p.linger_s
                self._emit("linger", linger_s=p.linger_s, until_s=run.linger_until_s)
            if run.linger_until_s is not None and t < run.linger_until_s:
                return None  # on station, repairing any loss, until the time is up
            return await self._finish(run, "complete", "the chain reaches the destination", 0)
        run.settle_until_s = None
        if state.status is Status.FAILED:
            return await self._finish(run, "failed", state.reason, 1)
        limit = self.mission.simulation.max_time + p.linger_s
        if t > limit:
            reason = f"mission time ran out ({limit:g} s, simulation.max_time)"
            self._emit("mission_failed", reason=reason)
            return await self._finish(run, "failed", reason, 1)
        return None

    def _targets(self, state: DeploymentState, commands: tuple[Command, ...]) -> list[Target]:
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
        targets = targets_for(
            state, commands, self._by_uav, self._stations, now_s=self.clock.now(),
            lead_s=self.params.carrot_lead_s,
            stale_after_s=5 * self.params.control_period_s + 0.5,
            keep_m=self._keep_m, lag_s=self.params.control_period_s + KEEP_RESPONSE_S,
        )  # fmt: skip
        return regain_targets(targets, self.vehicles)

    async def _send(self, targets: list[Target]) -> None:
        """Setpoints to the links, holds included: the executor's schedule is absolute
        (``next_tick += period``), a link's re-send timer starts from its last send, so
        under load only the executor keeps the 12.5 Hz."""
        assert self.frame is not None
        by_sysid = {v.sysid: v for v in self.vehicles}
        for target in targets:
            v = by_sysid[target.sysid]
            sp = self._setpoint(v, target)
            if sp is None:
                continue
            try:
                await self._goto(v, sp)
            except (LinkError, ValueError) as exc:
                self.log.warning("%s: setpoint not sent: %s", v.label, exc)

    def _setpoint(self, v: FleetVehicle, target: Target) -> GlobalSetpoint | None:
        """The target as a global setpoint; a non-finite one (a degenerate geometry, a
        corrupt value) becomes a hold where the vehicle was last seen, for that vehicle
        alone, with one event until its targets are finite again (None: nowhere to hold)."""
        assert self.frame is not None
        try:
            limited = within_limits(target, v.limits, self.params.carrot_lead_s)
            sp = to_global([limited], self.frame)[0]
        except ValueError as exc:
            if v.sysid not in self._not_finite:
                self._not_finite.add(v.sysid)
                self._emit("setpoint_replaced", sysid=v.sysid, uav_id=v.uav_id,
                           reason=str(exc), by="hold")  # fmt: skip
                self.log.warning("%s: %s; it holds where it was last seen", v.label, exc)
            here = v.position_m
            try:
                return None if here is None else to_global([Target(v.sysid, here)], self.frame)[0]
            except ValueError:
                return None
        self._not_finite.discard(v.sysid)
        return sp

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
            Target(v.sysid, v.position_m)
            for v in self.vehicles
            if v.airborne and not v.lost and v.position_m is not None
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
            await asyncio.gather(self.fleet.hold_all(keep), self.fleet.rtl_all(home))
        else:
            wait = self._landing_wall_s() if wait_landed else None
            await self.fleet.rtl_all(flying, wait_landed_s=wait)
        return Outcome(status, reason, code, result)

    def _result(self, run: _Run) -> SimulationResult:
        actual = {
            v.uav_id: v.position_m for v in self.vehicles if not v.lost and v.position_m is not None
        }
        return run.recorder.result(run.state, actual)

    def _flying(self) -> list[FleetVehicle]:
        return [v for v in self.vehicles if v.airborne and not v.lost]

    def _armed(self) -> list[FleetVehicle]:
        return [v for v in self.vehicles if not v.lost and v.latest().armed]

    def _wall(self, sim_s: float) -> float:
        return self.clock.loop_s(sim_s)

    def _landing_wall_s(self) -> float:
        return self._wall(self.params.landing_timeout_s)
