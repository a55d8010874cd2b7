"""The pre-flight gate of ``skyrelay gcs --real``: check every vehicle, show it, confirm.

``PreflightGate.run(mission, vehicles, clock)`` runs between discovery and the executor
(which arms): it watches each vehicle (:func:`watch`), waits a little for what the checks
read, reads the failsafe parameters, uploads the mission's geofence (FENCE mission
protocol) and sets its ceiling and reach, prints the table of :mod:`preflight_checks` to
``out``, then either raises :class:`PreflightRefusedError` naming the first failed check, or
asks the operator (``ask``, unless ``assume_yes``) and checks once more, just before the
executor arms, that every vehicle is still live (a fresh HEARTBEAT, time_boot_ms moving).

The fence goes up before the question, so that the table shows what each vehicle
accepted; a fence left on a vehicle the operator then does not fly is harmless.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import sys
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.prepare import STREAM_RATES_HZ, configure_streams, origin_for
from ground_station.links import (
    CAP_MISSION_FENCE,
    LinkError,
    MissionItem,
    MissionType,
    Telemetry,
)
from ground_station.links.flavours import strategy_for
from ground_station.preflight.checks import (
    Check,
    Liveness,
    MissionFence,
    PreflightParams,
    VehicleReport,
    check_autopilot,
    check_battery,
    check_failsafe,
    check_fence_action,
    check_gps,
    check_health,
    check_home,
    check_link,
    check_streams,
    check_terrain,
    fail,
    fence_done,
    mission_fence,
    refusal,
    render_table,
    skip,
    vehicle_fence,
)
from planner import GeoOrigin, Mission
from skyrelay.clock import Clock

log = logging.getLogger(__name__)
Ask = Callable[[str], Awaitable[str | None]]


class PreflightRefusedError(Exception):
    """A check failed (exit code 2); the message is one line naming vehicle and check."""


class PreflightStoppedError(Exception):
    """The operator said no, or stopped the run, before anything was armed (exit code 1)."""


@dataclass(frozen=True, slots=True)
class PreflightReport:
    vehicles: tuple[VehicleReport, ...]
    origin: GeoOrigin
    fence: MissionFence


class PreflightGate:
    """Checks, table, confirmation; one gate per run."""

    def __init__(
        self,
        params: PreflightParams,
        *,
        out: TextIO,
        assume_yes: bool = False,
        ask: Ask | None = None,
    ) -> None:
        if not assume_yes and ask is None:
            raise ValueError("without assume_yes, the gate needs a way to ask (ask=)")
        self.params = params
        self.out = out
        self.assume_yes = assume_yes
        self.ask = ask
        self.report: PreflightReport | None = None
        self._stop = asyncio.Event()

    def stop(self) -> None:
        """The operator stopped the run (SIGINT): nothing is armed, the gate says so."""
        self._stop.set()

    async def run(
        self, mission: Mission, vehicles: Sequence[FleetVehicle], clock: Clock
    ) -> PreflightReport:
        work = asyncio.ensure_future(self._run(mission, vehicles, clock))
        stop = asyncio.ensure_future(self._stop.wait())
        try:
            await asyncio.wait({work, stop}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stop.cancel()
            if not work.done():
                work.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await work
        if not work.done() or work.cancelled():
            raise PreflightStoppedError("stopped by the operator before arming; nothing was armed")
        return work.result()

    async def _run(
        self, mission: Mission, vehicles: Sequence[FleetVehicle], clock: Clock
    ) -> PreflightReport:
        p = self.params
        ordered = sorted(vehicles, key=lambda v: v.sysid)
        # ask for the telemetry first, as ground stations do: an autopilot with factory
        # settings (ArduCopter's SRn_* = 0) sends only HEARTBEAT until a ground station asks,
        # and every check below reads what the streams carry
        asked = await asyncio.gather(*(configure_streams(v, log) for v in ordered))
        since, before = clock.now(), [v.link.message_counts() for v in ordered]
        lives = await asyncio.gather(*(watch(v.link, clock, p.liveness_window_s) for v in ordered))
        await asyncio.gather(*(_settle(v.link, clock, p.settle_s, live)
                               for v, live in zip(ordered, lives, strict=True)))  # fmt: skip
        window_s = clock.now() - since
        streams = [
            check_streams(STREAM_RATES_HZ, a, _grown(b, v.link.message_counts()), window_s)
            for v, a, b in zip(ordered, asked, before, strict=True)
        ]
        homes = {v.sysid: v.latest().home for v in ordered}
        anchor = next((s for s in sorted(homes) if homes[s] is not None), None)
        if mission.origin is not None:
            origin, anchor = mission.origin, None
        elif anchor is not None:
            origin = origin_for(mission, homes[anchor])
        else:
            origin = GeoOrigin(0.0, 0.0)  # no home anywhere: the home rows fail first
        fence = mission_fence(mission, origin)
        reports = await asyncio.gather(*(
            self._vehicle(v, live, mission, origin, fence, streams=s,
                          anchored_here=v.sysid == anchor)
            for v, live, s in zip(ordered, lives, streams, strict=True)
        ))  # fmt: skip
        report = self.report = PreflightReport(tuple(reports), origin, fence)
        self._print(report, mission, clock)
        line = refusal(report.vehicles)
        if line is not None:
            raise PreflightRefusedError(line)
        if not self.assume_yes:
            assert self.ask is not None
            n = len(ordered)
            answer = await self.ask(
                f"Arm and fly {n} vehicle{'s' if n > 1 else ''} for real ({mission.name})? "
                "Type yes to go on: "
            )
            if (answer or "").strip().lower() != "yes":
                raise PreflightStoppedError("not confirmed; nothing was armed")
        await recheck(ordered, lives, clock, p)
        return report

    async def _vehicle(
        self,
        v: FleetVehicle,
        live: Liveness,
        mission: Mission,
        origin: GeoOrigin,
        fence: MissionFence,
        *,
        streams: Check,
        anchored_here: bool,
    ) -> VehicleReport:
        p = self.params
        t = v.latest()
        link = check_link(live, p)
        checks = [
            link,
            streams,
            check_autopilot(t),
            check_gps(t),
            check_battery(t, p.battery_reserve_pct),
            check_health(t),
            check_home(t),
            check_terrain(t.home, mission, origin, p, anchored_here=anchored_here),
        ]
        if not link.passed:
            checks += [skip("failsafe", "the link check failed"),
                       skip("geofence", "the link check failed")]  # fmt: skip
            return VehicleReport(v.sysid, tuple(checks))
        names = strategy_for(t.flavour).failsafe_params
        checks.append(check_failsafe(t.flavour, await _read(v.link, names), p))
        earlier = [c.name for c in checks if not c.passed]
        if earlier:
            checks.append(skip("geofence", f"{', '.join(earlier)} failed"))
        else:
            checks.append(await self._fence(v, t, origin, fence))
        return VehicleReport(v.sysid, tuple(checks))

    async def _fence(
        self, v: FleetVehicle, t: Telemetry, origin: GeoOrigin, fence: MissionFence
    ) -> Check:
        name = "geofence"
        if not t.has_capability(CAP_MISSION_FENCE):
            return fail(name, "no fence support: AUTOPILOT_VERSION lacks "
                        "MAV_PROTOCOL_CAPABILITY_MISSION_FENCE")  # fmt: skip
        assert t.home is not None  # the home check passed
        strategy = strategy_for(t.flavour)
        action_param = strategy.fence_action_param
        action = None if action_param is None else (
            await _read(v.link, (action_param,)))[action_param]  # fmt: skip
        refused = check_fence_action(t.flavour, action)
        if refused is not None:
            return refused
        assert action is not None
        read: dict[str, float | int] = {}
        for param, value in (await _read(v.link, strategy.fence_reads)).items():
            if value is None:
                return fail(name, f"cannot read {param}")
            read[param] = value
        vf = vehicle_fence(fence, t.home, origin, t.flavour, self.params, read=read)
        if not vf.home_inside(fence):
            return fail(name, f"home is {vf.home_distance_m:.0f} m from the fence's centre, "
                        f"outside its {fence.radius_m:.0f} m circle")  # fmt: skip
        circle = MissionItem.fence_circle(fence.center_lat_deg, fence.center_lon_deg,
                                          fence.radius_m)  # fmt: skip
        try:
            await v.link.upload_mission([circle], mission_type=MissionType.FENCE)
        except (LinkError, ValueError) as exc:
            return fail(name, f"fence upload refused: {exc}")
        before = await _read(v.link, tuple(p for p, _ in vf.settings))
        changed: list[tuple[str, float | int | None, float | int]] = []
        for param, value in vf.settings:
            try:
                echoed = await v.link.param_set(param, value)
            except (LinkError, ValueError) as exc:
                return fail(name, f"cannot set {param} = {value:g}: {exc}")
            changed.append((param, before[param], echoed))
        return fence_done(t.flavour, fence, vf, action, changed)

    def _print(self, report: PreflightReport, mission: Mission, clock: Clock) -> None:
        o = report.origin
        f = report.fence
        n = len(report.vehicles)
        lines = [
            f"pre-flight checks: {mission.name}, {n} vehicle{'s' if n > 1 else ''}, "
            f"speedup {clock.speedup:g}",
            f"mission frame origin {o.lat_deg:.7f}, {o.lon_deg:.7f}, {o.alt_m:.1f} m AMSL; "
            f"setpoints are SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_INT (altitude "
            f"AMSL = DEM + AGL)",
            f"geofence: inclusion circle r {f.radius_m:.0f} m at {f.center_lat_deg:.7f}, "
            f"{f.center_lon_deg:.7f}; ceiling {f.top_amsl_m:.0f} m AMSL (uav.altitude top over "
            "the highest ground in it)",
            render_table(report.vehicles),
        ]
        self.out.write("\n".join(lines) + "\n")
        self.out.flush()


# --- I/O helpers ---------------------------------------------------------------------------------
async def watch(link: Any, clock: Clock, window_s: float) -> Liveness:
    """Watch one vehicle for ``window_s`` mission seconds while asking it for
    AUTOPILOT_VERSION: when its time_boot_ms changes, how many packets arrive, whether it
    answers."""
    start = link.latest()
    wall = _wall(clock, window_s)
    answer = asyncio.ensure_future(_ask_version(link, wall))
    first: tuple[float, int] | None = None
    last: tuple[float, int] | None = None
    boot = start.time_boot_ms
    deadline = clock.now() + window_s
    try:
        while True:
            left = deadline - clock.now() if first is None else first[0] + window_s - clock.now()
            if left <= 0:
                break
            try:
                snap = await link.wait_until(
                    lambda t, b=boot: t.time_boot_ms is not None and t.time_boot_ms != b,
                    timeout_s=_wall(clock, left) + 0.01, what="time_boot_ms advancing",
                )  # fmt: skip
            except LinkError:
                break
            boot = snap.time_boot_ms
            here = (clock.now(), int(boot))
            if first is None:
                first = here
            last = here
        answer_error = await answer
    finally:
        answer.cancel()
    end = link.latest()
    return Liveness(
        heartbeat_age_s=end.heartbeat_age_s,
        boot_first_ms=None if first is None else first[1],
        boot_last_ms=None if last is None else last[1],
        watched_s=0.0 if first is None or last is None else last[0] - first[0],
        packets=end.link.received - start.link.received,
        answer_error=answer_error,
    )


async def _ask_version(link: Any, wall_s: float) -> str | None:
    try:
        await link.request_message("AUTOPILOT_VERSION")
        await link.wait_until(lambda t: t.capabilities is not None,
                              timeout_s=max(wall_s, 1.0), what="AUTOPILOT_VERSION")  # fmt: skip
    except (LinkError, ValueError) as exc:
        return str(exc)
    return None


async def _settle(link: Any, clock: Clock, settle_s: float, live: Liveness) -> None:
    """Give SYS_STATUS, GPS, battery and home ``settle_s`` to arrive; a vehicle that did
    not answer fails its link check anyway, and the rows show what it had sent."""
    if live.answer_error is not None:
        return
    with contextlib.suppress(LinkError, ValueError):
        await link.request_message("HOME_POSITION")

    def complete(t: Telemetry) -> bool:
        return None not in (t.health, t.gps, t.battery, t.home)

    with contextlib.suppress(LinkError):
        await link.wait_until(complete, timeout_s=_wall(clock, settle_s), what="telemetry")


def _grown(before: dict[str, int], after: dict[str, int]) -> dict[str, int]:
    return {kind: n - before.get(kind, 0) for kind, n in after.items()}


async def _read(link: Any, names: Sequence[str]) -> dict[str, float | int | None]:
    values: dict[str, float | int | None] = {}
    for name in names:
        try:
            values[name] = await link.param_get(name)
        except (LinkError, ValueError):
            values[name] = None
    return values


async def recheck(
    vehicles: Sequence[FleetVehicle], lives: Sequence[Liveness], clock: Clock, p: PreflightParams
) -> None:
    """Just before arming: every HEARTBEAT still fresh and time_boot_ms past what was seen."""

    async def one(v: FleetVehicle, live: Liveness) -> str | None:
        seen = live.boot_last_ms
        try:
            snap = await v.link.wait_until(
                lambda t: t.time_boot_ms is not None and (seen is None or t.time_boot_ms > seen),
                timeout_s=_wall(clock, 2 * p.liveness_window_s), what="time_boot_ms advancing",
            )  # fmt: skip
        except LinkError:
            return "time_boot_ms stopped advancing after the checks"
        age = snap.heartbeat_age_s
        if age is None or age > p.heartbeat_fresh_s:
            return f"HEARTBEAT went stale after the checks ({_age(age)} old)"
        return None

    results = await asyncio.gather(*(one(v, x) for v, x in zip(vehicles, lives, strict=True)))
    for v, why in zip(vehicles, results, strict=True):
        if why is not None:
            raise PreflightRefusedError(f"pre-flight check failed: sysid {v.sysid}: link: {why}")


def _age(age_s: float | None) -> str:
    return "never heard" if age_s is None else f"{age_s:.1f} s"


def _wall(clock: Clock, sim_s: float) -> float:
    return clock.loop_s(sim_s)


# --- asking the operator -------------------------------------------------------------------------
async def ask_stdin(prompt: str, *, out: TextIO = sys.stdout, fd: int | None = None) -> str | None:
    """Print ``prompt`` and read one line from standard input without blocking the event
    loop (the links keep their heartbeats going meanwhile); None at end of input."""
    fd = sys.stdin.fileno() if fd is None else fd
    out.write(prompt)
    out.flush()
    loop = asyncio.get_running_loop()
    done: asyncio.Future[str | None] = loop.create_future()
    chunks: list[bytes] = []

    def readable() -> None:
        try:
            data = os.read(fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:
            chunks.append(data)
        if (not data or b"\n" in data) and not done.done():
            text = b"".join(chunks).decode(errors="replace")
            done.set_result(text.splitlines()[0] if text else None)

    loop.add_reader(fd, readable)
    try:
        return await done
    finally:
        loop.remove_reader(fd)


__all__ = [
    "PreflightGate",
    "PreflightRefusedError",
    "PreflightReport",
    "PreflightStoppedError",
    "ask_stdin",
    "recheck",
    "watch",
]
