"""The live ground station as one ``asyncio.TaskGroup`` (STYLE seam 6).

``GcsApp.run()`` opens what the run needs, in order -- ``mission.tlog`` (every MAVLink
packet in and out, one unbuffered write each, so a killed run keeps everything up to
the kill), the MQTT publisher (its connection task; the broker must answer once at the
start, after that losing it never touches the mission), one connection per ``--vehicle``
URL (``make_connection``: the pymavlink or the MAVSDK backend) -- discovers the fleet,
with ``--real`` puts it through the pre-flight gate (preflight.py: checks, table,
geofence, confirmation; nothing is armed before), and runs in one task group: the executor, one
telemetry pump per vehicle (MQTT state) and the MQTT command reader. The executor's end
is everyone's end: the other tasks are cancelled, the links closed, the log closed.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ground_station.executor.events import live_event
from ground_station.executor.executor import MissionExecutor
from ground_station.executor.fleet import FleetError, FleetVehicle, discover
from ground_station.executor.network_view import EmulatorStatus, emulator_summary
from ground_station.executor.progress import Progress
from ground_station.executor.publish import MqttGlue
from ground_station.executor.types import (
    Control,
    ExecutorError,
    ExecutorParams,
    Outcome,
    StepView,
)
from ground_station.links import (
    BACKENDS,
    Endpoint,
    LinkConfig,
    LinkConnection,
    LinkError,
    PacketDirection,
    make_connection,
    wire,
)
from ground_station.links.codec import message_id
from ground_station.mqtt import MqttPublisher, MqttSettings, TelemetryError
from ground_station.preflight.gate import PreflightGate
from ground_station.tlog.errors import TlogError
from ground_station.tlog.refused import RefusedMarks
from ground_station.tlog.writer import TlogWriter
from planner import LinkModel, Mission
from skyrelay.clock import Clock, LoopClock, ScaledClock, check_speedup
from skyrelay.errors import RuntimeFaultError
from skyrelay.lockstep import LockstepError, LockstepLoop, Participant
from skyrelay.signing import Signing

log = logging.getLogger(__name__)
# believed unsigned with a key: a radio's own link reports (ArduPilot's accept_list)
RADIO_IDS = frozenset({message_id("RADIO_STATUS"), message_id("RADIO")})
MQTT_CONNECT_TIMEOUT_S = 5.0  # wall: the broker must answer once at the start
MIN_COMMAND_TIMEOUT_S = 0.1  # wall: a COMMAND_ACK's round trip does not speed up
MIN_CONFIRM_TIMEOUT_S = 0.25  # wall: a HEARTBEAT showing the new mode


_STOPS = (Control.INTERRUPT, Control.ABORT, Control.RTL)


class GcsRuntimeError(RuntimeFaultError):
    """A runtime fault: exit code 3, one line."""


@dataclass(frozen=True, slots=True, kw_only=True)
class GcsConfig:
    """Everything ``skyrelay gcs`` was asked to do, validated at the edge."""

    mission: Mission
    endpoints: tuple[Endpoint, ...]
    out_dir: Path
    mqtt: MqttSettings | None = None
    speedup: float = 1.0
    discovery_timeout_s: float = 30.0  # wall
    params: ExecutorParams = field(default_factory=ExecutorParams)
    progress: bool | None = None  # None: redraw when stderr is a terminal
    backend: str = "pymavlink"  # the links: "pymavlink" or "mavsdk" (links.BACKENDS)
    # --real: checks, table and confirmation between discovery and arming (preflight.py)
    preflight: PreflightGate | None = None
    run_kind: str = "live"  # what report.json calls the run: "live" or "SIL"
    emulator_port: int | None = None  # the network emulator's control port (network_view.py)
    lockstep: tuple[str, int] | None = None  # the lockstep clock to join (host, TCP port)
    signing_key: bytes | None = None  # MAVLink 2 signing: every endpoint signs and checks
    fleet_sysids: tuple[int, ...] | None = None  # the explicit fleet (--sysids, [fleet])
    pictures: bool = True  # the PNGs beside report.json at the end (--no-pictures: none)

    def __post_init__(self) -> None:
        if not self.endpoints:
            raise ValueError("at least one vehicle endpoint is needed")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        check_speedup(self.speedup)
        ids = self.fleet_sysids
        if ids is not None and len(ids) != self.mission.uav.count:
            raise ValueError(f"--sysids: {len(ids)} system ids for the mission's "
                             f"{self.mission.uav.count} vehicles (uav.count)")  # fmt: skip
        if self.lockstep is not None and self.backend != "pymavlink":
            raise ValueError(f"--backend {self.backend} runs on the wall clock: lockstep needs "
                             "the pymavlink backend")  # fmt: skip


def link_config_for(speedup: float, resend_period_s: float) -> LinkConfig:
    """The links' timings for a fleet at ``speedup``: ``for_speedup`` scales what feeds the
    vehicles' timers (heartbeats, setpoint re-sends); the command and confirmation timeouts
    scale too, down to a floor for the network's own round trip. Unscaled, one lost
    COMMAND_ACK would cost 1 s of wall time, 20 s of mission time at 20x, and a vehicle
    asked back into OFFBOARD would stay out of it for that long."""
    base = LinkConfig(setpoint_period_s=resend_period_s)
    scaled = base.for_speedup(speedup)
    if speedup <= 1.0:
        return scaled
    return replace(
        scaled,
        command_timeout_s=max(MIN_COMMAND_TIMEOUT_S, base.command_timeout_s / speedup),
        confirm_timeout_s=max(MIN_CONFIRM_TIMEOUT_S, base.confirm_timeout_s / speedup),
    )


class TlogSink:
    """The links' packet sink: every packet to mission.tlog; a failing disk is remembered.
    A refused packet is logged as received and marked in mission.tlog.refused."""

    def __init__(self, writer: TlogWriter) -> None:
        self.writer = writer
        self.marks = RefusedMarks(writer.path)
        self.error: TlogError | None = None
        self.packets_in = self.packets_out = self.packets_rejected = 0

    def __call__(self, direction: PacketDirection, unix_time_s: float, raw: bytes) -> None:
        if self.error is not None:
            return
        try:
            offset = self.writer.bytes_written
            self.writer.write(raw, round(unix_time_s * 1e6))  # rounded: see transport.boot_ms
            if direction is PacketDirection.REJECTED:
                self.marks.add(offset)
        except TlogError as exc:  # the mission goes on; the exit code will say so
            self.error = exc
            log.error("mission.tlog: %s; no more packets are logged", exc)
            return
        if direction is PacketDirection.IN:
            self.packets_in += 1
        elif direction is PacketDirection.REJECTED:
            self.packets_rejected += 1  # in the tlog as received, and marked
        else:
            self.packets_out += 1

    def endpoint(self) -> EndpointSink:
        return EndpointSink(self)


class EndpointSink:
    """One endpoint's packets to the tlog. Until :meth:`settle`, where each system id's
    received frames lie in it: a system id discovery then does not fly on this endpoint
    (a stray vehicle, or a spoofed id heard before the fleet was known) has its frames
    marked refused after the fact, as the endpoint refuses them from then on."""

    def __init__(self, sink: TlogSink) -> None:
        self.sink = sink
        self._heard: dict[int, list[int]] | None = {}

    def __call__(self, direction: PacketDirection, unix_time_s: float, raw: bytes) -> None:
        offset = self.sink.writer.bytes_written
        self.sink(direction, unix_time_s, raw)
        if self._heard is not None and direction is PacketDirection.IN:
            self._heard.setdefault(wire.header_fields(raw)[1], []).append(offset)

    def settle(self, flown: set[int], gcs_sysid: int) -> None:
        """Mark what was heard here of any system id but ``flown`` (and ours: echoes)."""
        keep = {*flown, gcs_sysid, 0}
        heard, self._heard = self._heard or {}, None
        refused = sorted(o for sysid, offsets in heard.items() if sysid not in keep
                         for o in offsets)  # fmt: skip
        try:
            self.sink.marks.add_many(refused)
        except TlogError as exc:
            log.error("mission.tlog: %s", exc)


class _Tee:
    def __init__(self, *listeners: Any) -> None:
        self.listeners = [x for x in listeners if x is not None]

    def on_event(self, payload: dict[str, Any]) -> None:
        for x in self.listeners:
            x.on_event(payload)

    def on_step(self, view: StepView) -> None:
        for x in self.listeners:
            x.on_step(view)


@dataclass(frozen=True, slots=True)
class RunSummary:
    outcome: Outcome
    tlog_path: Path
    packets_in: int
    packets_out: int
    tlog_error: str | None
    vehicles: tuple[FleetVehicle, ...]
    emulator: dict[str, Any] | None = None  # the network emulator's counters at the end
    packets_refused: int = 0  # received, logged and marked, not believed (refused.py)


class GcsApp:
    def __init__(self, config: GcsConfig, *, clock: Clock | None = None) -> None:
        self.config = config
        # in lockstep the clock is the loop's, known once run() runs on it
        self.clock: Clock = clock or ScaledClock(config.speedup)
        self.participant: Participant | None = None
        self._lost: str | None = None
        self.executor: MissionExecutor | None = None
        self._pending: list[Control] = []
        self.emulator: EmulatorStatus | None = None
        if config.emulator_port is not None:
            self.emulator = EmulatorStatus(config.emulator_port)

    def control(self, command: Control | str) -> None:
        """An operator command (SIGINT, MQTT); before the executor exists, kept for it."""
        if self.executor is not None:
            self.executor.control(command)
        else:
            self._pending.append(Control(command))
            gate = self.config.preflight
            if gate is not None and Control(command) in _STOPS:
                gate.stop()  # nothing is armed yet: the run ends there

    async def run(self) -> RunSummary:
        cfg = self.config
        if cfg.lockstep is not None:
            loop = asyncio.get_running_loop()
            if not isinstance(loop, LockstepLoop):
                raise GcsRuntimeError("lockstep needs a LockstepLoop (skyrelay.lockstep.new_loop)")
            self.clock = LoopClock(loop)
        try:
            cfg.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise GcsRuntimeError(
                f"--out {cfg.out_dir}: cannot create it: {exc.strerror or exc}"
            ) from None
        tlog_path = cfg.out_dir / "mission.tlog"
        try:
            writer = TlogWriter(tlog_path)
        except TlogError as exc:
            raise GcsRuntimeError(str(exc)) from None
        try:
            sink = TlogSink(writer)
        except TlogError as exc:
            writer.close()
            raise GcsRuntimeError(str(exc)) from None
        try:
            outcome, vehicles = await self._run(sink)
        except asyncio.CancelledError:
            if self._lost is None:
                raise
            task = asyncio.current_task()
            if task is not None:
                task.uncancel()
            raise GcsRuntimeError(f"lockstep: {self._lost}") from None
        finally:
            if self.participant is not None:
                self.participant.close()
            writer.close(fsync=True)
            sink.marks.close()
        return RunSummary(
            outcome, tlog_path, sink.packets_in, sink.packets_out,
            None if sink.error is None else str(sink.error), tuple(vehicles),
            emulator=await self._emulator_report(vehicles), packets_refused=sink.packets_rejected,
        )  # fmt: skip

    async def _run(self, sink: TlogSink) -> tuple[Outcome, list[FleetVehicle]]:
        cfg = self.config
        mission = cfg.mission
        # the links re-send the latest setpoint when a step is late (the 10 Hz floor)
        link_config = link_config_for(self.clock.speedup, cfg.params.resend_period_s)
        async with contextlib.AsyncExitStack() as stack:
            mqtt = None
            if cfg.mqtt is not None:
                mqtt_log = log.getChild("mqtt")
                mqtt = await stack.enter_async_context(
                    MqttPublisher(cfg.mqtt, mission=mission.name, logger=mqtt_log)
                )
                # at the start a broker that does not answer is one clear error, not retries
                mqtt_log.setLevel(logging.ERROR)
                try:
                    await mqtt.wait_connected(MQTT_CONNECT_TIMEOUT_S)
                except TelemetryError as exc:
                    raise GcsRuntimeError(str(exc)) from None
                finally:
                    mqtt_log.setLevel(logging.NOTSET)
            await self._join()
            unix_time = getattr(self.clock, "unix_time", None) or time.time
            conns = []
            sinks: list[EndpointSink] = []
            # one ledger of streams for every endpoint (a frame believed on one is a replay
            # on the others), a link id each; a radio's own reports may come unsigned
            keyed = (
                None if cfg.signing_key is None
                else Signing(cfg.signing_key, unix_clock=unix_time, allow_unsigned=RADIO_IDS)
            )  # fmt: skip
            for index, ep in enumerate(cfg.endpoints):
                signing = None if keyed is None else keyed.sibling(index % 256)
                endpoint_sink = sink.endpoint()
                sinks.append(endpoint_sink)
                conn = make_connection(
                    cfg.backend, ep, config=link_config, packet_sink=endpoint_sink,
                    clock=self.clock.now,
                    wall_clock=unix_time, signing=signing,
                    on_suspect=functools.partial(_suspected, mqtt, self.clock),
                )  # fmt: skip
                try:
                    await stack.enter_async_context(conn)
                except LinkError as exc:
                    raise GcsRuntimeError(str(exc)) from None
                conns.append(conn)
            if self.participant is not None:
                self.participant.ready()
            vehicles = await self._discover(conns, sinks, stack)
            if cfg.preflight is not None:
                await cfg.preflight.run(mission, vehicles, self.clock)
            glue = (
                MqttGlue(mqtt, comm_range_m=mission.uav.comm_range, clock_now=self.clock.now,
                         speedup=self.clock.speedup, link_model=LinkModel.from_mission(mission),
                         emulator=self.emulator)
                if mqtt is not None else None
            )  # fmt: skip
            progress = Progress(mission.name, tty=cfg.progress)
            executor = self.executor = MissionExecutor(
                mission, vehicles, self.clock, params=cfg.params, listener=_Tee(glue, progress)
            )
            for command in self._pending:
                executor.control(command)
            failure: ExecutorError | None = None
            outcome: Outcome | None = None
            async with asyncio.TaskGroup() as tg:
                helpers = []
                if glue is not None and mqtt is not None:
                    for v in vehicles:
                        conn = conns[v.endpoint_index]
                        helpers.append(tg.create_task(glue.pump(v, conn), name=f"pump {v.sysid}"))
                    helpers.append(tg.create_task(_commands(mqtt, executor), name="mqtt commands"))
                if self.emulator is not None:
                    helpers.append(tg.create_task(self.emulator.poll(), name="emulator status"))
                try:
                    outcome = await executor.run()
                except ExecutorError as exc:
                    failure = exc
                finally:
                    for task in helpers:
                        task.cancel()
            if self.participant is not None:
                # out of the world at the end of this tick, before the links and the broker
                # are let go: the world freezes where the mission ended, the same every run
                await self.participant.leave()
            if failure is not None:
                raise GcsRuntimeError(str(failure))
            assert outcome is not None
            progress.close()
            return outcome, vehicles

    async def _join(self) -> None:
        """In lockstep: join the clock (the loop's clock becomes the world's, frozen until
        our sockets are open and we say ready)."""
        where = self.config.lockstep
        if where is None:
            return
        loop = asyncio.get_running_loop()
        assert isinstance(loop, LockstepLoop)
        participant = Participant(loop, "gcs", logger=log.getChild("lockstep"))
        main = asyncio.current_task()

        def lost(reason: str) -> None:
            self._lost = reason
            if main is not None:
                main.cancel()

        participant.on_lost = lost
        try:
            await participant.connect(*where)
        except LockstepError as exc:
            raise GcsRuntimeError(str(exc)) from None
        self.participant = participant
        if isinstance(self.clock, LoopClock):
            self.clock.epoch_unix_s = participant.epoch_unix_s

    async def _discover(
        self,
        conns: Sequence[LinkConnection],
        sinks: Sequence[EndpointSink],
        stack: contextlib.AsyncExitStack,
    ) -> list[FleetVehicle]:
        count = self.config.mission.uav.count
        try:
            found = await discover(conns, count, timeout_s=self.config.discovery_timeout_s,
                                   sysids=self.config.fleet_sysids)  # fmt: skip
        except FleetError as exc:
            raise GcsRuntimeError(f"{exc}{_refused_hint(conns)}") from None
        for index, conn in enumerate(conns):  # the fleet, each on its one endpoint
            flown = {d.sysid for d in found if d.endpoint_index == index}
            conn.keep_only(flown)
            sinks[index].settle(flown, LinkConfig().gcs_sysid)
        vehicles = []
        for d in found:
            conn = conns[d.endpoint_index]
            link = await stack.enter_async_context(conn.link(d.sysid))
            # both backends have an endpoint; the LinkConnection protocol does not say so
            v = FleetVehicle(d.sysid, link, str(getattr(conn, "endpoint", "?")))
            v.endpoint_index = d.endpoint_index
            vehicles.append(v)
        log.info("fleet: system ids %s", [v.sysid for v in vehicles])
        return vehicles

    async def _emulator_report(self, vehicles: Sequence[FleetVehicle]) -> dict[str, Any] | None:
        """The emulator's counters at the end, for report.json (None without one)."""
        if self.emulator is None:
            return None
        with contextlib.suppress(OSError):
            await self.emulator.ask()
        return emulator_summary(self.emulator.latest, {v.sysid: v.uav_id for v in vehicles})


def _refused_hint(conns: Sequence[LinkConnection]) -> str:
    """Why a vehicle may not have been heard: frames refused for want of the key."""
    refused: Counter[str] = Counter()
    signing = getattr(conns[0], "signing", None) if conns else None  # one ledger for all
    if signing is not None:
        refused.update({r.value: n for r, n in signing.rejected.items()})
    if not refused:
        return ""
    what = ", ".join(f"{n} {why.replace('_', ' ')}" for why, n in sorted(refused.items()))
    return f"; refused for the signing key: {what} (is each vehicle given the same key?)"


def _suspected(mqtt: MqttPublisher | None, clock: Clock, sysid: int, addr: tuple[str, int],
               count: int) -> None:  # fmt: skip
    """A stranger claims a pinned system id: the operator hears of it (the link logs it)."""
    if mqtt is not None:
        mqtt.publish_event(live_event("spoof_suspected", clock.now(), sysid=sysid,
                                      address=f"{addr[0]}:{addr[1]}", count=count))  # fmt: skip


async def _commands(mqtt: MqttPublisher, executor: MissionExecutor) -> None:
    async for command in mqtt.commands():
        executor.control(command)
