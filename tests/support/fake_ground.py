"""Fake vehicles on the ground for the pre-flight gate: telemetry that ages on the running
loop's virtual clock (``VirtualClock``), parameters, AUTOPILOT_VERSION, arming. They
follow the VehicleLink protocol (tests/ground_station/test_fakes_follow_the_link_protocol.py)."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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
from planner import load_mission, mission_to_geodetic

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
              "RTL_RETURN_ALT": 60.0,
              "GF_ACTION": 2, "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}  # fmt: skip
AP_PARAMS = {"FS_GCS_ENABLE": 1, "SYSID_MYGCS": 255, "FS_OPTIONS": 16, "FS_GCS_TIMEOUT": 5.0,
             "RTL_ALT": 1500, "FENCE_ENABLE": 0, "FENCE_TYPE": 7,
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
        self.streams: dict[str, tuple[float, float]] = {}  # asked for: rate, since when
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

    async def set_message_interval(self, message: str, rate_hz: float) -> None:
        self.calls.append(("set_message_interval", (message, rate_hz)))
        if not self.answers:
            raise LinkTimeoutError(f"set_message_interval({message}): no COMMAND_ACK",
                                   command="set_message_interval", sysid=self.sysid)  # fmt: skip
        self.streams[message] = (rate_hz, self.clock.now())

    async def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        self.calls.append(("request_data_stream", (stream_id, rate_hz)))

    def message_counts(self) -> dict[str, int]:
        """Each stream asked for, at its rate since it was asked."""
        now = self.clock.now()
        return {name: int((now - since) * hz) for name, (hz, since) in self.streams.items()}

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
