"""MissionExecutor against fake links on a virtual clock (a unit test of its logic).

The fakes are kinematic vehicles that obey global position setpoints with velocity
feed-forward like a position controller (``v = Kp (p_sp - p) + v_ff``, speed-limited),
report telemetry as the real links do (``Telemetry`` snapshots, heartbeat ages on the
mission clock) and can fall silent. Time is virtual: each sleep of the executor moves
the world forward, so a whole demo mission flies in a few seconds and every number is
repeatable. Over real UDP with the simulated fleet: tests/integration.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from support.fake_flight import MAX_H_MPS, MISSIONS, FakeClock, FakeLink

from ground_station.executor import (
    Control,
    ExecutorParams,
    FleetVehicle,
    MissionExecutor,
    Outcome,
    StepView,
)
from ground_station.links import (
    Flavour,
)
from planner import Mission, load_mission
from planner.geo import LocalFrame
from planner.report import build_report


class Recorder:
    """ExecutorListener keeping every event; ``at`` runs an action once at a mission time."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self.steps = 0
        self.actions: list[tuple[Callable[[StepView], bool], Callable[[StepView], None]]] = []

    def on_event(self, payload: dict[str, Any]) -> None:
        self.events.append(payload)

    def on_step(self, view: StepView) -> None:
        self.steps += 1
        for item in list(self.actions):
            when, action = item
            if when(view):
                self.actions.remove(item)
                action(view)

    def kinds(self, kind: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e["kind"] == kind]


@dataclass
class Rig:
    mission: Mission
    clock: FakeClock
    links: dict[int, FakeLink]
    executor: MissionExecutor
    recorder: Recorder

    def run(self) -> Outcome:
        return asyncio.run(self.executor.run())

    def link_of_uav(self, uav_id: int) -> FakeLink:
        v = next(v for v in self.executor.vehicles if v.uav_id == uav_id)
        return self.links[v.sysid]


@pytest.fixture(scope="module")
def demo() -> Mission:
    return load_mission(MISSIONS / "demo.toml")


def make_rig(mission: Mission, *, flavour: Flavour = Flavour.PX4, **params: float) -> Rig:
    assert mission.origin is not None
    frame = LocalFrame(mission.origin)
    clock = FakeClock()
    base = mission.base_m
    links: dict[int, FakeLink] = {}
    for sysid in range(1, mission.uav.count + 1):
        x = float(base[0]) + 10.0 * ((sysid - 1) % 3 - 1)
        y = float(base[1]) + 10.0 * ((sysid - 1) // 3 - 1)
        ground = mission.terrain.height_at_point(x, y)
        links[sysid] = FakeLink(sysid, frame, (x, y, ground), clock, flavour=flavour)
    vehicles = [FleetVehicle(s, link, f"fake://{s}") for s, link in links.items()]
    recorder = Recorder()
    executor = MissionExecutor(
        mission, vehicles, clock, params=ExecutorParams(**params), listener=recorder
    )
    return Rig(mission, clock, links, executor, recorder)


def phases_of(events: list[dict[str, Any]], uav_id: int) -> list[str]:
    return [e["to"] for e in events if e["kind"] == "state" and e["uav_id"] == uav_id]


@dataclass
class Flown:
    rig: Rig
    outcome: Outcome
    start_s: dict[int, float]  # mission clock when the deployment began, per vehicle


@pytest.fixture(scope="module")
def flown(demo: Mission) -> Flown:
    """The demo mission flown once by fake PX4s (several tests look at it)."""
    rig = make_rig(demo)
    start: dict[int, float] = {}
    rig.recorder.actions.append(
        (lambda v: True, lambda v: start.update(dict.fromkeys(rig.links, rig.clock.t)))
    )
    return Flown(rig, rig.run(), start)


def test_demo_mission_completes_with_fake_vehicles(flown: Flown) -> None:
    outcome = flown.outcome
    assert outcome.status == "complete", outcome.reason
    assert outcome.exit_code == 0
    assert outcome.result is not None
    report = build_report(outcome.result)
    assert report["reached_target"]
    assert report["constraints"]["all_links_within_range"]
    assert report["constraints"]["min_obstacle_clearance_m"] > 0
    assert report["constraints"]["altitude_band_ok"]
    # every dispatched UAV went Assigned -> Explore -> Occupied, in that order
    used = [u["id"] for u in report["uavs"]]
    assert len(used) >= 3
    for uav_id in used:
        assert phases_of(flown.rig.recorder.events, uav_id) == ["assigned", "explore", "occupied"]
    # the nodes are where the relays were seen hovering: within the margin of the plan
    planned = {e["uav_id"]: e["node_m"] for e in flown.rig.recorder.kinds("node_occupied")}
    for u in report["uavs"]:
        assert math.dist(u["actual_position"], planned[u["id"]]) < 0.5


def test_report_paths_are_observed_positions_every_half_second(flown: Flown) -> None:
    result = flown.outcome.result
    assert result is not None
    for uav_id, path in result.paths_m.items():
        assert len(path) >= 10, uav_id
        steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
        # 0.5 s apart at up to 12 m/s, and a last sample at the Occupied event
        assert np.all(steps <= 0.5 * MAX_H_MPS * 1.2 + 1.0)


def test_every_airborne_vehicle_gets_at_least_10_hz_setpoints(flown: Flown) -> None:
    rig = flown.rig
    end = rig.clock.t
    for link in rig.links.values():
        times = np.array([t for t in link.setpoints if t >= flown.start_s[link.sysid]])
        assert len(times) / (end - flown.start_s[link.sysid]) >= 10.0
        assert np.max(np.diff(times)) <= 0.1 + 1e-9


def test_relays_keep_station_and_spares_go_home_at_the_end(flown: Flown) -> None:
    result = flown.outcome.result
    assert result is not None
    relays = {o for o in result.state.node_owner if o is not None}
    for v in flown.rig.executor.vehicles:
        last = flown.rig.links[v.sysid].commands[-1]
        assert last == ("mode AUTO.LOITER" if v.uav_id in relays else "mode AUTO.RTL")


def test_streams_are_configured_and_the_climb_reaches_the_base_altitude(demo: Mission) -> None:
    rig = make_rig(demo)
    seen: list[float] = []
    rig.recorder.actions.append(
        (lambda v: True, lambda v: seen.extend(float(link.p[2]) for link in rig.links.values()))
    )
    rig.recorder.actions.append((lambda v: True, lambda v: rig.executor.control(Control.ABORT)))
    rig.run()
    assert seen == pytest.approx([float(demo.base_m[2])] * len(rig.links), abs=1.0)
    for link in rig.links.values():
        assert link.intervals["GLOBAL_POSITION_INT"] == 10.0
        assert link.intervals["LOCAL_POSITION_NED"] == 0.0


def test_uav_numbers_go_to_the_vehicles_furthest_towards_the_destination(demo: Mission) -> None:
    rig = make_rig(demo)
    rig.recorder.actions.append((lambda v: True, lambda v: rig.executor.control(Control.ABORT)))
    rig.run()
    unit = (demo.target_m - demo.base_m)[:2]
    unit /= np.linalg.norm(unit)
    ahead = {
        v.uav_id: float((np.array(rig.links[v.sysid].home_m[:2]) - demo.base_m[:2]) @ unit)
        for v in rig.executor.vehicles
    }
    order = [ahead[i] for i in sorted(ahead)]
    assert order == sorted(order, reverse=True)


def test_a_silent_vehicle_is_lost_within_the_timeout_and_a_spare_replaces_it(
    demo: Mission,
) -> None:
    rig = make_rig(demo, heartbeat_timeout_s=3.0)
    silenced: dict[str, float] = {}

    def silence(view: StepView) -> None:
        rig.link_of_uav(1).silent = True
        silenced["t"] = view.time_s

    occupied = lambda v: v.state.uav(1).phase.value == "occupied"  # noqa: E731
    rig.recorder.actions.append((occupied, silence))
    outcome = rig.run()
    lost = [e for e in rig.recorder.kinds("vehicle_lost") if e["uav_id"] == 1]
    assert len(lost) == 1
    assert "no HEARTBEAT" in lost[0]["reason"]
    # the last heartbeat came at most 1 s before the silence; lost within timeout + a step
    assert lost[0]["time_s"] - silenced["t"] <= 3.0 + 1.0 + 0.2
    assert phases_of(rig.recorder.events, 1)[-1] == "lost"
    replace = [e for e in rig.recorder.kinds("dispatched") if e.get("task") == "replace"]
    assert replace, "a spare should take over the lost node"
    assert outcome.status == "complete", outcome.reason
    assert outcome.exit_code == 0


def test_a_moment_when_nobody_is_heard_is_an_outage(demo: Mission) -> None:
    rig = make_rig(demo, heartbeat_timeout_s=2.0)
    marks: dict[str, float] = {}

    def all_silent(view: StepView) -> None:
        marks["planner_t"] = view.time_s
        marks["clock_t"] = rig.clock.t
        for link in rig.links.values():
            link.silent = True

    def all_back(view: StepView) -> None:
        for link in rig.links.values():
            link.silent = False

    rig.recorder.actions.append((lambda v: v.time_s >= 20.0, all_silent))
    outcome_box: list[Outcome] = []

    async def go() -> None:
        task = asyncio.create_task(rig.executor.run())
        while "clock_t" not in marks:  # noqa: ASYNC110 - yields to the executor's steps
            await asyncio.sleep(0)
        while rig.clock.t < marks["clock_t"] + 10.0:  # 10 s of silence, then everyone back
            await rig.clock.sleep(0.5)
        all_back(None)
        rig.recorder.actions.append((lambda v: True, lambda v: marks.update(after=v.time_s)))
        rig.recorder.actions.append((lambda v: True, lambda v: rig.executor.control("abort")))
        outcome_box.append(await task)

    asyncio.run(go())
    assert not rig.recorder.kinds("vehicle_lost")
    assert len(rig.recorder.kinds("link_outage")) == 1
    assert len(rig.recorder.kinds("link_restored")) == 1
    # the planner's clock stood still while nobody was heard
    assert marks["after"] - marks["planner_t"] < 3.0
    assert outcome_box[0].status == "aborted"


@pytest.mark.parametrize("late_s", [1.5, None])
def test_after_an_outage_each_vehicle_gets_a_timeout_to_be_heard(
    demo: Mission, late_s: float | None
) -> None:
    """The radio brings the fleet back one by one: vehicle 1's news comes ``late_s`` after
    the others' (None: never). Its silence during the outage does not count."""
    timeout = 2.0
    rig = make_rig(demo, heartbeat_timeout_s=timeout)
    marks: dict[str, float] = {}

    def all_silent(view: StepView) -> None:
        if "silent_t" not in marks:
            marks["silent_t"] = rig.clock.t
            for link in rig.links.values():
                link.silent = True

    def timeline(dt: float) -> None:  # on the virtual clock itself: no second sleeper
        if "silent_t" not in marks or "aborted" in marks:
            return
        back = marks["silent_t"] + 10.0
        if rig.clock.t >= back:
            for uav_id in range(2, demo.uav.count + 1):
                rig.link_of_uav(uav_id).silent = False
        if late_s is not None and rig.clock.t >= back + late_s:
            rig.link_of_uav(1).silent = False
        if rig.clock.t >= back + timeout + 3.0:
            marks["aborted"] = rig.clock.t
            rig.executor.control("abort")

    rig.clock.world.append(timeline)
    rig.recorder.actions.append((lambda v: v.time_s >= 20.0, all_silent))
    outcome = rig.run()
    assert len(rig.recorder.kinds("link_outage")) == 1
    assert len(rig.recorder.kinds("link_restored")) == 1
    lost = rig.recorder.kinds("vehicle_lost")
    if late_s is not None:
        assert not lost
    else:
        assert [e["uav_id"] for e in lost] == [1]
        # a full timeout after the link came back (mission time runs again from there)
        restored_t = rig.recorder.kinds("link_restored")[0]["time_s"]
        assert timeout - 0.2 <= lost[0]["time_s"] - restored_t <= timeout + 0.5
    assert outcome.status == "aborted"


def test_losing_more_vehicles_than_the_spares_fails_with_the_reason(demo: Mission) -> None:
    rig = make_rig(demo, heartbeat_timeout_s=2.0)

    def silence_all_but_one(view: StepView) -> None:
        for uav_id in range(2, demo.uav.count + 1):
            rig.link_of_uav(uav_id).silent = True

    rig.recorder.actions.append(
        (lambda v: v.state.uav(1).phase.value == "occupied", silence_all_but_one)
    )
    outcome = rig.run()
    assert outcome.status == "failed"
    assert outcome.exit_code == 1
    assert "fleet exhausted" in outcome.reason
    # the one left flying (UAV 1, a relay) goes home
    assert "mode AUTO.RTL" in rig.link_of_uav(1).commands


def test_pause_freezes_the_planner_and_resume_goes_on(demo: Mission) -> None:
    rig = make_rig(demo)
    marks: dict[str, float] = {}

    def pause(view: StepView) -> None:
        marks["paused_at"] = view.time_s
        marks["clock_at"] = rig.clock.t
        rig.executor.control(Control.PAUSE)

    def resume_later(view: StepView) -> None:
        marks["resumed_first_step"] = view.time_s

    rig.recorder.actions.append((lambda v: v.time_s >= 10.0, pause))
    outcome_box: list[Outcome] = []

    async def go() -> None:
        task = asyncio.create_task(rig.executor.run())
        while "paused_at" not in marks:  # noqa: ASYNC110 - yields to the executor's steps
            await asyncio.sleep(0)
        # 30 s of mission clock pass while paused; the planner's time must not move
        while rig.clock.t < marks["clock_at"] + 30.0:
            await rig.clock.sleep(0.5)
        rig.recorder.actions.append((lambda v: True, resume_later))
        rig.executor.control(Control.RESUME)
        rig.recorder.actions.append((lambda v: True, lambda v: rig.executor.control("abort")))
        outcome_box.append(await task)

    asyncio.run(go())
    kinds = [e["kind"] for e in rig.recorder.events]
    assert kinds.index("paused") < kinds.index("resumed")
    assert marks["resumed_first_step"] - marks["paused_at"] < 1.0
    assert outcome_box[0].status == "aborted"


def test_abort_holds_every_vehicle_at_once(demo: Mission) -> None:
    rig = make_rig(demo)
    rig.recorder.actions.append(
        (lambda v: v.state.uav(2).phase.value == "explore", lambda v: rig.executor.control("abort"))
    )
    outcome = rig.run()
    assert outcome.status == "aborted"
    assert outcome.exit_code == 1
    command = rig.recorder.kinds("command")[0]
    aborted = rig.recorder.kinds("aborted")[0]
    assert aborted["time_s"] - command["time_s"] <= 1.0
    for link in rig.links.values():
        assert link.commands[-1] == "mode AUTO.LOITER"
    assert outcome.result is not None
    assert build_report(outcome.result)["reached_target"] is False


def test_rtl_command_sends_every_airborne_vehicle_home(demo: Mission) -> None:
    rig = make_rig(demo, flavour=Flavour.ARDUPILOT)
    rig.recorder.actions.append((lambda v: v.time_s >= 20.0, lambda v: rig.executor.control("rtl")))
    outcome = rig.run()
    assert outcome.status == "rtl"
    assert outcome.exit_code == 1
    for link in rig.links.values():
        assert link.commands[-1] == "mode RTL"


def test_interrupt_waits_until_the_fleet_has_landed(demo: Mission) -> None:
    rig = make_rig(demo)
    for link in rig.links.values():  # RTL lands: disarm once on the ground at home

        def land(dt: float, link: FakeLink = link) -> None:
            if "RTL" in link.mode and link.p[2] <= link.home_m[2] + 0.5:
                link.armed = False

        rig.clock.world.append(land)
    rig.recorder.actions.append(
        (lambda v: v.time_s >= 15.0, lambda v: rig.executor.control(Control.INTERRUPT))
    )
    outcome = rig.run()
    assert outcome.status == "interrupted"
    assert all(not link.armed for link in rig.links.values())


def test_a_vehicle_that_slips_into_hold_is_asked_back(demo: Mission) -> None:
    rig = make_rig(demo)

    def slip(view: StepView) -> None:
        rig.link_of_uav(1).mode = "AUTO.LOITER"  # PX4's offboard-loss failsafe

    rig.recorder.actions.append((lambda v: v.time_s >= 5.0, slip))
    rig.recorder.actions.append(
        (lambda v: v.time_s >= 30.0, lambda v: rig.executor.control("abort"))
    )
    rig.run()
    recovered = rig.recorder.kinds("mode_recovered")
    assert [e["uav_id"] for e in recovered] == [1]
    assert not rig.recorder.kinds("vehicle_lost")


def test_a_vehicle_whose_failsafe_sends_it_home_is_lost(demo: Mission) -> None:
    rig = make_rig(demo)
    rig.recorder.actions.append(
        (lambda v: v.time_s >= 5.0, lambda v: setattr(rig.link_of_uav(1), "mode", "AUTO.RTL"))
    )
    rig.recorder.actions.append(
        (lambda v: v.time_s >= 8.0, lambda v: rig.executor.control("abort"))
    )
    rig.run()
    lost = rig.recorder.kinds("vehicle_lost")
    assert [e["uav_id"] for e in lost] == [1]
    assert "AUTO.RTL" in lost[0]["reason"]


@pytest.mark.parametrize("bad", [math.nan, -math.inf])
def test_a_non_finite_target_holds_that_vehicle_alone(
    demo: Mission, bad: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A NaN or inf target (a degenerate geometry, a corrupt value) for one vehicle, 15 s of
    mission time long: that vehicle holds where it was seen, with one event; the others
    get their setpoints all along, and the mission completes."""
    import ground_station.executor.executor as executor_module  # noqa: PLC0415

    rig = make_rig(demo)
    real = executor_module.regain_targets
    poisoned: dict[str, Any] = {}

    def poison(targets: list[Any], vehicles: Any) -> list[Any]:
        out = real(targets, vehicles)
        t = rig.executor.mission_time()
        if 20.0 <= t < 35.0 and out:
            victim = poisoned.setdefault("sysid", out[0].sysid)
            out = [
                type(x)(x.sysid, np.array([bad, 0.0, 0.0]), x.velocity_mps)
                if x.sysid == victim
                else x
                for x in out
            ]
        return out

    monkeypatch.setattr(executor_module, "regain_targets", poison)
    outcome = rig.run()
    assert outcome.status == "complete", outcome.reason
    victim = poisoned["sysid"]
    replaced = rig.recorder.kinds("setpoint_replaced")
    assert [e["sysid"] for e in replaced] == [victim]  # once, not at every step
    assert "not finite" in replaced[0]["reason"]
    # while poisoned, the victim still got setpoints (holds) and so did every other flyer
    start = rig.executor._t0
    assert start is not None
    for sysid, link in rig.links.items():
        during = [s for s in link.setpoints if 22.0 <= s - start <= 33.0]
        if sysid == victim or link.armed:
            assert len(during) >= 10 * 11, (sysid, len(during))
    assert all(np.isfinite(link.p).all() for link in rig.links.values())
