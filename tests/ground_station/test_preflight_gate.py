"""The pre-flight gate over configurable fake links (unit test of its logic; the real thing
over UDP against the simulated fleet is tests/integration/test_gcs_real.py): what it asks
the vehicles, what it writes to them and when, the table, the question and the re-check."""

from __future__ import annotations

import asyncio
import io
import re
from collections.abc import Callable
from typing import Any

import pytest
from support.fake_ground import (
    MISSION,
    PX4_PARAMS,
    FakeLink,
    VirtualClock,
)

from ground_station.executor.fleet import FleetVehicle
from ground_station.executor.prepare import STREAM_RATES_HZ
from ground_station.links import (
    Flavour,
    GpsInfo,
    MissionType,
)
from ground_station.preflight.checks import CHECKS, PreflightParams
from ground_station.preflight.gate import (
    PreflightGate,
    PreflightRefusedError,
    PreflightStoppedError,
)
from planner import Mission
from skyrelay.lockstep import run_on_virtual_time


def fleet(clock: VirtualClock, n: int = 3, **per: dict[str, Any]) -> list[FleetVehicle]:
    """``n`` vehicles; ``per`` maps "sysid2" to the FakeLink options of vehicle 2."""
    out = []
    for sysid in range(1, n + 1):
        link = FakeLink(sysid, clock, **per.get(f"sysid{sysid}", {}))
        out.append(FleetVehicle(sysid, link, "fake"))
    return out


def run_gate(
    vehicles: list[FleetVehicle],
    clock: VirtualClock,
    *,
    mission: Mission = MISSION,
    answer: str | None = None,
    during_ask: Callable[[PreflightGate], None] | None = None,
) -> tuple[str, list[str]]:
    out = io.StringIO()
    asked: list[str] = []

    async def ask(prompt: str) -> str | None:
        asked.append(prompt)
        if during_ask is not None:
            during_ask(gate)
            await asyncio.sleep(10)
        return answer

    gate = PreflightGate(PreflightParams(), out=out, assume_yes=answer is None and
                         during_ask is None, ask=ask)  # fmt: skip
    try:
        run_on_virtual_time(gate.run(mission, vehicles, clock))
    finally:
        out.seek(0)
    return out.getvalue(), asked


def test_a_ready_fleet_passes_and_gets_the_mission_fence() -> None:
    clock = VirtualClock()
    vehicles = fleet(clock, 2, sysid2={"flavour": Flavour.ARDUPILOT})
    table, asked = run_gate(vehicles, clock)
    assert asked == []  # --yes
    assert table.count(" ok ") == 2 * len(CHECKS)
    px4, ap = (v.link for v in vehicles)
    for link in (px4, ap):
        uploads = [c[1] for c in link.writes() if c[0] == "upload_mission"]
        assert len(uploads) == 1
        items, kind = uploads[0]
        assert kind is MissionType.FENCE
        assert [i.command for i in items] == [5003]
    # the fence goes up first, then its parameters; ArduPilot's is enabled last
    assert [c[1][0] for c in ap.writes() if c[0] == "param_set"] == [
        "FENCE_ALT_MAX", "FENCE_RADIUS", "FENCE_TYPE", "FENCE_ENABLE"]  # fmt: skip
    assert ap.writes()[0][0] == "upload_mission"
    assert ap.params["FENCE_ENABLE"] == 1
    assert [c[1][0] for c in px4.writes() if c[0] == "param_set"] == [
        "GF_MAX_VER_DIST", "GF_MAX_HOR_DIST"]  # fmt: skip
    assert "FENCE_ENABLE 0->1" in table
    assert "SET_POSITION_TARGET_GLOBAL_INT in MAV_FRAME_GLOBAL_INT" in table


def test_a_recording_is_refused_and_nothing_is_written_to_it() -> None:
    clock = VirtualClock()
    vehicles = fleet(clock, 2, sysid2={"answers": False})
    with pytest.raises(PreflightRefusedError, match=r"^pre-flight check failed: sysid 2: link: "
                       r"no answer to our request"):  # fmt: skip
        run_gate(vehicles, clock)
    recording = vehicles[1].link
    assert recording.writes() == []
    assert [c for c in recording.calls if c[0] == "param_get"] == []
    # the others passed, and got their fence: the table shows what they accepted
    assert vehicles[0].link.writes()


@pytest.mark.parametrize(
    ("options", "says"),
    [
        ({"frozen": True}, r"time_boot_ms did not advance"),
        ({"boot_rate": 4.0}, r"time_boot_ms ran (3\.9|4\.[01])\dx our clock"),
        ({"heartbeat_age_s": 9.0}, r"HEARTBEAT 9\.0 s old"),
    ],
)
def test_a_frozen_or_foreign_paced_stream_is_refused(options: dict[str, Any], says: str) -> None:
    clock = VirtualClock()
    vehicles = fleet(clock, 1, sysid1=options)
    with pytest.raises(PreflightRefusedError, match="sysid 1: link: ") as exc:
        run_gate(vehicles, clock)
    assert re.search(says, str(exc.value)), exc.value
    assert vehicles[0].link.writes() == []


def test_a_failing_vehicle_gets_no_fence_and_failsafes_it_cannot_read_fail() -> None:
    clock = VirtualClock()
    no_gcs_fs = dict(PX4_PARAMS)
    del no_gcs_fs["NAV_DLL_ACT"]
    vehicles = fleet(clock, 2, sysid1={"gps": GpsInfo(1, 0, None, None)},
                     sysid2={"params": no_gcs_fs})  # fmt: skip
    with pytest.raises(PreflightRefusedError) as exc:
        run_gate(vehicles, clock)
    assert str(exc.value).startswith("pre-flight check failed: sysid 1: gps: no 3D fix")
    assert "(and 1 more failed check" in str(exc.value)
    assert all(v.link.writes() == [] for v in vehicles)


def test_no_answer_means_nothing_is_armed_and_yes_goes_on() -> None:
    clock = VirtualClock()
    with pytest.raises(PreflightStoppedError, match="not confirmed; nothing was armed"):
        run_gate(fleet(clock, 2), clock, answer="no")
    clock = VirtualClock()
    _, asked = run_gate(fleet(clock, 2), clock, answer="YES ")
    assert asked == ["Arm and fly 2 vehicles for real (demo)? Type yes to go on: "]


def test_a_stop_while_asking_ends_the_run_before_arming() -> None:
    clock = VirtualClock()
    with pytest.raises(PreflightStoppedError, match="stopped by the operator before arming"):
        run_gate(fleet(clock, 1), clock, during_ask=lambda gate: gate.stop())


def test_a_vehicle_that_goes_stale_after_the_checks_is_refused_before_arming() -> None:
    clock = VirtualClock()
    vehicles = fleet(clock, 1)

    def go_stale(gate: PreflightGate) -> None:
        vehicles[0].link.stale_after_s = clock.now()

    out = io.StringIO()

    async def ask(prompt: str) -> str:
        go_stale(gate)
        await clock.sleep(5.0)  # the operator takes 5 s of mission time to answer
        return "yes"

    gate = PreflightGate(PreflightParams(), out=out, ask=ask)
    with pytest.raises(PreflightRefusedError, match=r"sysid 1: link: .* after the checks"):
        run_on_virtual_time(gate.run(MISSION, vehicles, clock))


def test_the_streams_are_asked_for_before_anything_is_checked() -> None:
    # an autopilot with factory settings (ArduCopter's SRn_* = 0) sends only HEARTBEAT
    # until asked; one that does not answer is asked once, not once per stream
    clock = VirtualClock()
    vehicles = fleet(clock, 2, sysid2={"answers": False})
    with pytest.raises(PreflightRefusedError):
        run_gate(vehicles, clock)
    calls = vehicles[0].link.calls
    asked = [i for i, (name, _) in enumerate(calls) if name == "set_message_interval"]
    assert [calls[i][1] for i in asked] == list(STREAM_RATES_HZ.items())
    assert asked == list(range(len(STREAM_RATES_HZ)))  # first, before any other request
    silent = [c for c in vehicles[1].link.calls if c[0] == "set_message_interval"]
    assert silent == [("set_message_interval", next(iter(STREAM_RATES_HZ.items())))]
