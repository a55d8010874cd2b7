"""The pre-flight gate over configurable fake links (unit test of its logic; the real thing
over UDP against the simulated fleet is tests/integration/test_gcs_real.py): what it asks
the vehicles, what it writes to them and when, the table, the question and the re-check."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import re
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import pytest

from ground_station.executor.fleet import FleetVehicle
from ground_station.links import (
    SENSOR_PREARM_CHECK,
    Battery,
    Flavour,
    GpsInfo,
    HomePosition,
    LandedState,
    LinkStats,
    LinkTimeoutError,
    MissionItem,
    MissionType,
    SensorHealth,
    Telemetry,
)
from ground_station.preflight.checks import PreflightParams
from ground_station.preflight.gate import (
    PreflightGate,
    PreflightRefusedError,
    PreflightStoppedError,
)
from planner import Mission, load_mission, mission_to_geodetic
from skyrelay.lockstep import run_on_virtual_time

MISSION = load_mission(Path(__file__).resolve().parents[2] / "missions" / "demo.toml")
# the gate judges pacing at 50x: run with nothing else on the cores


class VirtualClock:
    """Mission time = the running loop's virtual clock (the gate runs on virtual time:
    its watch windows and timeouts take no wall time and no machine load changes them)."""

    speedup = 1.0

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    def loop_s(self, sim_s: float) -> float:
        return max(0.0, sim_s)

    async def sleep(self, duration_s: float) -> None:
        await asyncio.sleep(max(0.0, duration_s))

    async def sleep_until(self, time_s: float) -> None:
        await asyncio.sleep(max(0.0, time_s - self.now()))


ALL = 0x3FFFFFF | SENSOR_PREARM_CHECK
PX4_PARAMS = {"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 10, "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0,
              "GF_ACTION": 2, "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}  # fmt: skip
AP_PARAMS = {"FS_GCS_ENABLE": 1, "SYSID_MYGCS": 255, "FENCE_ENABLE": 0, "FENCE_TYPE": 7,
             "FENCE_ACTION": 1, "FENCE_ALT_MAX": 100.0, "FENCE_RADIUS": 300.0}  # fmt: skip


def home_at_base(k: int) -> HomePosition:
    origin = MISSION.origin
    assert origin is not None
    x, y = float(MISSION.base_m[0]) + 5 * k, float(MISSION.base_m[1])
    z = MISSION.terrain.height_at_point(x, y)
    lat, lon, alt = mission_to_geodetic(x, y, z, origin)
    return HomePosition(float(lat), float(lon), float(alt))


class FakeLink:
    """A vehicle on the ground whose time_boot_ms follows ``clock`` (times ``boot_rate``)."""

    def __init__(self, sysid: int, clock: VirtualClock, *, flavour: Flavour = Flavour.PX4,
                 answers: bool = True, boot_rate: float = 1.0, frozen: bool = False,
                 params: dict[str, float] | None = None, stale_after_s: float | None = None,
                 **changes: Any) -> None:  # fmt: skip
        self.sysid = sysid
        self.clock = clock
        self.answers = answers
        self.boot_rate = boot_rate
        self.frozen = frozen
        self.stale_after_s = stale_after_s
        self.params = dict(params if params is not None else
                           (PX4_PARAMS if flavour is Flavour.PX4 else AP_PARAMS))  # fmt: skip
        self.calls: list[tuple[str, Any]] = []
        self.capabilities: int | None = None
        self.base = Telemetry(
            sysid=sysid, flavour=flavour, vehicle_type=2, armed=False, mode="AUTO.LOITER",
            custom_mode=0, base_mode=0, system_status=3, position=None, velocity_ned_mps=None,
            heading_deg=None, landed_state=LandedState.ON_GROUND,
            battery=Battery(16.8, 0.0, 95), gps=GpsInfo(3, 12, 0.8, 1.2),
            health=SensorHealth(ALL, ALL, ALL), home=home_at_base(sysid), heartbeat_age_s=0.4,
            link=LinkStats(), status_text=None, time_boot_ms=None,
        )  # fmt: skip
        self.base = dataclasses.replace(self.base, **changes)

    def latest(self) -> Telemetry:
        now = self.clock.now()
        stale = self.stale_after_s is not None and now > self.stale_after_s
        frozen_at = self.stale_after_s if stale else None
        t = frozen_at if frozen_at is not None else now
        boot = 1000 if self.frozen else int(self.boot_rate * t * 10) * 100  # 10 Hz positions
        age = (now - frozen_at) if frozen_at is not None else self.base.heartbeat_age_s
        return dataclasses.replace(
            self.base, time_boot_ms=boot, heartbeat_age_s=age,
            link=LinkStats(received=int(t * 20)), capabilities=self.capabilities,
        )  # fmt: skip

    async def wait_until(
        self, predicate: Callable[[Telemetry], bool], *, timeout_s: float, what: str
    ) -> Telemetry:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while not predicate(snap := self.latest()):
            if loop.time() > deadline:
                raise LinkTimeoutError(f"{what}: not reached", command=what, sysid=self.sysid)
            await asyncio.sleep(0.001)
        return snap

    async def request_message(self, message: str) -> None:
        self.calls.append(("request_message", message))
        await asyncio.sleep(0.001)
        if not self.answers:
            raise LinkTimeoutError(f"request_message({message}): no COMMAND_ACK",
                                   command="request_message", sysid=self.sysid)  # fmt: skip
        if message == "AUTOPILOT_VERSION":
            self.capabilities = 0x4000 | 0x2000

    async def param_get(self, name: str) -> float:
        self.calls.append(("param_get", name))
        if name not in self.params:
            raise LinkTimeoutError(f"param_get({name}): no PARAM_VALUE", command="param_get",
                                   sysid=self.sysid)  # fmt: skip
        return self.params[name]

    async def param_set(self, name: str, value: float) -> float:
        self.calls.append(("param_set", (name, value)))
        self.params[name] = value
        return value

    async def upload_mission(
        self, items: Sequence[MissionItem], *, mission_type: MissionType = MissionType.MISSION
    ) -> None:
        self.calls.append(("upload_mission", (tuple(items), mission_type)))

    def writes(self) -> list[tuple[str, Any]]:
        return [c for c in self.calls if c[0] in ("param_set", "upload_mission")]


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
    assert table.count(" ok ") == 2 * 9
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
