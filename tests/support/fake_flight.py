"""Fake vehicles that fly: kinematics, modes and telemetry on a stepped virtual clock
(``FakeClock``: every sleep moves the world forward by its duration). The executor's
tests fly whole missions with them; they follow the VehicleLink protocol
(tests/ground_station/test_fakes_follow_the_link_protocol.py)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ground_station.links import (
    AltitudeFrame,
    Flavour,
    GlobalPosition,
    HomePosition,
    LandedState,
    LinkStats,
    LinkTimeoutError,
    Telemetry,
)
from planner.geo import LocalFrame

MISSIONS = __import__("pathlib").Path(__file__).resolve().parents[2] / "missions"
KP_PER_S = 0.95
MAX_H_MPS = 12.0
MAX_V_MPS = 3.0
TICK_S = 0.02


class FakeClock:
    """Virtual mission time: every sleep moves the world forward by its duration."""

    speedup = 1.0

    def __init__(self) -> None:
        self.t = 0.0
        self.world: list[Callable[[float], None]] = []

    def now(self) -> float:
        return self.t

    def loop_s(self, sim_s: float) -> float:
        return max(0.0, sim_s)

    async def sleep(self, duration_s: float) -> None:
        if duration_s > 0:
            end = self.t + duration_s
            while self.t < end - 1e-12:
                dt = min(TICK_S, end - self.t)
                self.t += dt
                for advance in self.world:
                    advance(dt)
        await asyncio.sleep(0)

    async def sleep_until(self, time_s: float) -> None:
        await self.sleep(time_s - self.t)


@dataclass
class FakeLink:
    """One vehicle: kinematics, modes, telemetry; ``silent`` stops both directions."""

    sysid: int
    frame: LocalFrame
    home_m: tuple[float, float, float]
    clock: FakeClock
    flavour: Flavour = Flavour.PX4
    mode: str = "AUTO.LOITER"
    armed: bool = False
    silent: bool = False
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sp: np.ndarray | None = None
    ff: np.ndarray | None = None
    setpoints: list[float] = field(default_factory=list)  # mission times they arrived
    commands: list[str] = field(default_factory=list)
    intervals: dict[str, float] = field(default_factory=dict)
    last_hb_s: float = 0.0
    boot_ms: int = 0
    resend_s: float = 0.1  # like the real links: the latest setpoint again after this

    def __post_init__(self) -> None:
        self.p = np.array(self.home_m, dtype=np.float64)
        self.clock.world.append(self.advance)

    @property
    def control_mode(self) -> str:
        return "OFFBOARD" if self.flavour is Flavour.PX4 else "GUIDED"

    def advance(self, dt: float) -> None:
        now = self.clock.t
        if not self.silent:
            if math.floor(now) != math.floor(now - dt):
                self.last_hb_s = now
            self.boot_ms = round(now * 1000)
            if self.sp is not None and self.setpoints and now - self.setpoints[-1] >= self.resend_s:
                self.setpoints.append(now)
        if not self.armed:
            return
        if self.mode == self.control_mode and self.sp is not None:
            want = KP_PER_S * (self.sp - self.p) + (self.ff if self.ff is not None else 0.0)
        elif "RTL" in self.mode:
            want = KP_PER_S * (np.array(self.home_m) - self.p)
        else:
            want = np.zeros(3)
        h = math.hypot(want[0], want[1])
        if h > MAX_H_MPS:
            want[:2] *= MAX_H_MPS / h
        want[2] = min(max(want[2], -MAX_V_MPS), MAX_V_MPS)
        self.v = want
        self.p = self.p + want * dt

    def latest(self) -> Telemetry:
        lat, lon, alt = self.frame.to_geodetic(*self.p)
        hlat, hlon, halt = self.frame.to_geodetic(*self.home_m)
        airborne = self.p[2] > self.home_m[2] + 0.5
        return Telemetry(
            sysid=self.sysid, flavour=self.flavour, vehicle_type=2, armed=self.armed,
            mode=self.mode, custom_mode=0, base_mode=0, system_status=4,
            position=GlobalPosition(lat, lon, alt, alt - halt),
            velocity_ned_mps=(float(self.v[1]), float(self.v[0]), float(-self.v[2])),
            heading_deg=0.0,
            landed_state=LandedState.IN_AIR if airborne else LandedState.ON_GROUND,
            battery=None, gps=None, health=None, home=HomePosition(hlat, hlon, halt),
            heartbeat_age_s=self.clock.t - self.last_hb_s, link=LinkStats(),
            status_text=None, time_boot_ms=self.boot_ms,
        )  # fmt: skip

    async def wait_until(
        self, predicate: Callable[[Telemetry], bool], *, timeout_s: float, what: str
    ) -> Telemetry:
        end = self.clock.t + timeout_s
        while not predicate(snap := self.latest()):
            if self.clock.t >= end:
                raise LinkTimeoutError(f"{what}: timeout", command=what, sysid=self.sysid)
            await self.clock.sleep(0.1)
        return snap

    async def set_message_interval(self, message: str, rate_hz: float) -> None:
        self._reply(f"interval {message}")
        self.intervals[message] = rate_hz

    async def request_data_stream(self, stream_id: int, rate_hz: int) -> None:
        self._reply(f"data stream {stream_id}")

    async def param_get(self, name: str) -> float:
        """The speed limits its kinematics keep (as the firmware names them); nothing else."""
        self._reply(f"param_get {name}")
        h, v = MAX_H_MPS, MAX_V_MPS
        if self.flavour is Flavour.PX4:
            limits = {"MPC_XY_VEL_MAX": h, "MPC_Z_VEL_MAX_UP": v, "MPC_Z_VEL_MAX_DN": v}
        else:  # cm/s
            limits = {"WPNAV_SPEED": h * 100, "WPNAV_SPEED_UP": v * 100, "WPNAV_SPEED_DN": v * 100}
        if name not in limits:
            raise LinkTimeoutError(f"param_get({name}): no PARAM_VALUE", command="param_get",
                                   sysid=self.sysid)  # fmt: skip
        return limits[name]

    async def start_offboard_control(self, takeoff_alt_m: float, *, timeout_s: float) -> Telemetry:
        self._reply("start_offboard_control")
        self.armed, self.mode = True, self.control_mode
        self.sp = np.array(self.home_m) + np.array([0.0, 0.0, takeoff_alt_m])
        self.ff = None
        return await self.wait_until(
            lambda t: t.position is not None and t.position.alt_rel_m > takeoff_alt_m - 0.5,
            timeout_s=timeout_s, what="climb",
        )  # fmt: skip

    async def goto_global(
        self,
        lat_deg: float,
        lon_deg: float,
        alt_m: float,
        *,
        frame: AltitudeFrame,
        velocity_ned_mps: tuple[float, float, float] | None = None,
    ) -> None:
        assert frame is AltitudeFrame.AMSL
        if self.silent:
            return
        self.sp = np.array(self.frame.to_mission(lat_deg, lon_deg, alt_m))
        self.ff = None
        if velocity_ned_mps is not None:
            vn, ve, vd = velocity_ned_mps
            self.ff = np.array([ve, vn, -vd])
        self.setpoints.append(self.clock.t)

    async def set_mode(self, name: str) -> None:
        self._reply(f"mode {name}")
        self.mode = name

    async def hold(self) -> None:
        await self.set_mode("AUTO.LOITER" if self.flavour is Flavour.PX4 else "LOITER")

    async def rtl(self) -> None:
        await self.set_mode("AUTO.RTL" if self.flavour is Flavour.PX4 else "RTL")

    async def land(self) -> None:
        await self.set_mode("AUTO.LAND")

    def _reply(self, command: str) -> None:
        if self.silent:
            raise LinkTimeoutError(f"{command}: no answer", command=command, sysid=self.sysid)
        self.commands.append(command)
