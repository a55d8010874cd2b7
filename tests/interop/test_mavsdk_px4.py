"""MAVSDK-Python 4.x (native binding) flies the PX4 flavour: the real client, real UDP."""

from __future__ import annotations

import asyncio
import contextlib
import math

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.timeout(180)]
SPEEDUP = "4"


async def first(agen, cond, timeout_s: float, what: str):
    """The first item of a MAVSDK stream that satisfies ``cond`` (or fail after timeout)."""

    async def scan():
        async for item in agen:
            if cond(item):
                return item
        raise AssertionError(f"{what}: stream ended")

    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except TimeoutError:
        raise AssertionError(f"timed out waiting for {what}") from None
    finally:
        await agen.aclose()


async def fly(port: int) -> dict[str, object]:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    result: dict[str, object] = {}
    async with Mavsdk(config) as mavsdk:
        await asyncio.wait_for(mavsdk.add_any_connection(f"udpin://0.0.0.0:{port}"), 10)
        system = await asyncio.wait_for(mavsdk.first_autopilot(timeout_s=10.0), 15)
        assert system is not None, "no autopilot found"
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        offboard = OffboardAsync(system)

        def healthy(h) -> bool:
            return all((h.is_global_position_ok, h.is_home_position_ok, h.is_armable,
                        h.is_local_position_ok))  # fmt: skip

        health = await first(telemetry.subscribe_health(), healthy, 20, "health ok")
        result["health"] = health
        home = await first(telemetry.subscribe_home(), lambda h: True, 10, "home")
        position = await first(telemetry.subscribe_position(), lambda p: True, 10, "position")
        result["position"] = (position.latitude_deg, position.longitude_deg)
        assert math.isclose(position.latitude_deg, home.latitude_deg, abs_tol=1e-6)
        await asyncio.wait_for(action.set_takeoff_altitude(20.0), 10)
        await asyncio.wait_for(action.arm(), 10)
        await asyncio.wait_for(action.takeoff(), 10)
        up = await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 19.5,
                         40, "20 m after takeoff")  # fmt: skip
        result["takeoff_alt"] = up.relative_altitude_m
        target = PositionNedYaw(15.0, -10.0, -25.0, 90.0)
        await asyncio.wait_for(offboard.set_position_ned(target), 10)
        await asyncio.wait_for(offboard.start(), 15)

        def reached(pv) -> bool:
            p = pv.position
            return math.dist((p.north_m, p.east_m, p.down_m), (15.0, -10.0, -25.0)) < 1.0

        await first(telemetry.subscribe_position_velocity_ned(), reached, 40, "offboard target")
        result["offboard_mode"] = await first(telemetry.subscribe_flight_mode(), lambda m: True,
                                              5, "flight mode")  # fmt: skip
        await asyncio.wait_for(offboard.stop(), 10)
        await asyncio.wait_for(action.land(), 10)
        await first(telemetry.subscribe_in_air(), lambda in_air: not in_air, 60, "landed")
        with contextlib.suppress(Exception):  # PX4 may have disarmed after COM_DISARM_LAND
            await asyncio.wait_for(action.disarm(), 10)
        await first(telemetry.subscribe_armed(), lambda armed: not armed, 15, "disarmed")
    return result


def test_mavsdk_flies_the_px4_flavour(fleet_factory) -> None:
    fleet = fleet_factory("--flavor", "px4", "--speedup", SPEEDUP)
    result = asyncio.run(fly(fleet.base_port))
    assert result["takeoff_alt"] > 19.5
    assert result["offboard_mode"].name == "OFFBOARD"
    status = fleet.status(1)
    assert not status["armed"]
    assert status["on_ground"]
    assert not status["crashed"]
    assert status["frames"]["handler_errors"] == 0
    assert fleet.stop() == 0
