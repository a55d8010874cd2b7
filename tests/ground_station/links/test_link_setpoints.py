"""Setpoint streaming and the per-flavour "get airborne" sequences, against a scripted peer."""

from __future__ import annotations

import asyncio

import pytest
from support.link_peer import ARDUPILOT, PX4, Connect, eventually, run_virtual

from ground_station.links import AltitudeFrame, CommandRejectedError, LinkConfig

pytestmark = pytest.mark.integration

PERIOD_S = 0.04
FAST = LinkConfig(
    heartbeat_period_s=0.1,
    command_timeout_s=0.3,
    confirm_timeout_s=1.5,
    setpoint_period_s=PERIOD_S,
    velocity_hold_s=0.3,
)


def test_position_setpoint_is_streamed_until_land(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                await link.goto_global(47.4, 8.55, 35.0, frame=AltitudeFrame.RELATIVE_HOME)
                await eventually(lambda: len(v.setpoints) >= 10)
                sp = v.setpoints[-1]
                assert (sp.lat_int, sp.lon_int, sp.alt) == (474000000, 85500000, 35.0)
                assert (sp.coordinate_frame, sp.type_mask) == (6, 0xDF8)
                assert (sp.target_system, sp.target_component) == (1, 1)
                assert len({m.time_boot_ms for m in v.setpoints}) > 1  # fresh each time
                # A newer setpoint replaces the old one in the stream.
                await link.goto_global(47.41, 8.55, 600.0, frame=AltitudeFrame.AMSL)
                await eventually(lambda: v.setpoints[-1].coordinate_frame == 5)
                assert v.setpoints[-1].alt == 600.0
                await link.land()
                assert link.latest().mode == "LAND"
                stopped_at = link.setpoints_sent
                await asyncio.sleep(PERIOD_S * 5)  # long enough for several more, were any due
                assert link.setpoints_sent == stopped_at

    run_virtual(body())


def test_velocity_setpoint_decays_to_hover(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                await link.set_velocity_ned(2.0, -1.0, 0.0)
                await eventually(lambda: any(m.vx == 0.0 for m in v.setpoints))
                moving = [m for m in v.setpoints if m.vx == 2.0]
                assert moving
                assert all(
                    (m.vy, m.coordinate_frame, m.type_mask) == (-1.0, 1, 3527) for m in moving
                )
                first_hover = next(i for i, m in enumerate(v.setpoints) if m.vx == 0.0)
                assert all(m.vx == 0.0 for m in v.setpoints[first_hover:])

    run_virtual(body())


def test_px4_streams_setpoints_before_offboard_then_arms(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                t = await link.start_offboard_control(25.0, timeout_s=5)
                assert t.mode == "OFFBOARD"
                assert t.armed
                assert t.position is not None
                assert t.position.alt_rel_m >= 24.0
            first_mode = v.events.index("cmd 176")
            assert v.events[:first_mode].count("sp") >= FAST.offboard_warmup_setpoints
            assert v.events.index("cmd 176") < v.events.index("cmd 400")
            assert "cmd 22" not in v.events  # climbs in OFFBOARD, no NAV_TAKEOFF
            mode_cmd = [c for c in v.commands if c[0] == 176]
            assert mode_cmd == [(176, 0)]
            assert v.custom_mode == 6 << 16

    run_virtual(body())


def test_ardupilot_guided_arm_takeoff_then_targets(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                t = await link.start_offboard_control(12.0, timeout_s=5)
                assert (t.mode, t.armed) == ("GUIDED", True)
                await eventually(lambda: "sp" in v.events)
            assert [c for c, _ in v.commands] == [176, 400, 22]
            assert v.events.index("sp") > v.events.index("cmd 22")
            assert v.custom_mode == 4

    run_virtual(body())


def test_lost_setpoints_are_covered_by_the_stream(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.armed = True
            async with conn.link(1) as link:
                peer.inbound.drop_next["SET_POSITION_TARGET_GLOBAL_INT"] = 3
                await link.goto_global(47.3985, 8.546, 40.0, frame=AltitudeFrame.RELATIVE_HOME)
                t = await link.wait_until(
                    lambda t: t.position is not None and abs(t.position.alt_rel_m - 40.0) < 0.1,
                    timeout_s=3,
                    what="reach setpoint",
                )
                assert t.position is not None
                assert t.position.lat_deg == pytest.approx(47.3985)

    run_virtual(body())


def test_a_refused_disarm_keeps_the_stream_alive(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            async with conn.link(1) as link:
                await link.goto_global(47.4, 8.55, 30.0, frame=AltitudeFrame.RELATIVE_HOME)
                v.ack_script[400] = [1]  # TEMPORARILY_REJECTED: "not landed"
                with pytest.raises(CommandRejectedError):
                    await link.disarm()
                before = len(v.setpoints)
                await eventually(lambda: len(v.setpoints) > before + 3)

    run_virtual(body())
