"""Parameter and mission protocols against a scripted peer, clean and lossy."""

from __future__ import annotations

import struct

import pytest
from support.link_peer import ARDUPILOT, PX4, Connect, run_virtual

from ground_station.links import (
    AltitudeFrame,
    LinkConfig,
    LinkTimeoutError,
    MissionItem,
    MissionRejectedError,
    MissionType,
    ParamRejectedError,
)

pytestmark = pytest.mark.integration

FAST = LinkConfig(
    heartbeat_period_s=0.1,
    command_timeout_s=0.25,
    command_retries=3,
    param_timeout_s=0.2,
    param_retries=4,
    mission_timeout_s=0.2,
    mission_retries=8,
)
INT8, INT32, REAL32 = 2, 6, 9


def test_px4_int_params_are_bytewise(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            v.param("COM_OF_LOSS_T", 1.0, REAL32)
            v.param("COM_OBL_RC_ACT", 0, INT32)
            v.param("MAV_SYS_ID", 1, INT32)
            async with conn.link(1) as link:
                assert await link.param_get("MAV_SYS_ID") == 1  # not 1.4e-45
                assert await link.param_get("COM_OF_LOSS_T") == pytest.approx(1.0)
                assert await link.param_set("COM_OBL_RC_ACT", 5) == 5
                assert v.params["COM_OBL_RC_ACT"] == (struct.pack("<i", 5), INT32)
                # A value whose bits are a float32 signalling NaN survives exactly.
                assert await link.param_set("MAV_SYS_ID", 0x7F800001) == 0x7F800001
                assert v.params["MAV_SYS_ID"][0] == struct.pack("<i", 0x7F800001)
                assert await link.param_set("COM_OF_LOSS_T", 2.5) == pytest.approx(2.5)

    run_virtual(body())


def test_ardupilot_int_params_are_c_cast(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.param("FS_GCS_ENABLE", 0, INT8)
            async with conn.link(1) as link:
                assert await link.param_get("FS_GCS_ENABLE") == 0
                assert await link.param_set("FS_GCS_ENABLE", 1) == 1
                assert v.params["FS_GCS_ENABLE"] == (struct.pack("<f", 1.0), INT8)
                with pytest.raises(ValueError, match=r"param_set\(FS_GCS_ENABLE, 1.5\)"):
                    await link.param_set("FS_GCS_ENABLE", 1.5)

    run_virtual(body())


def test_refused_and_unknown_params(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, [2], autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[2]
            v.param("STAT_RUNTIME", 100, INT32)
            v.read_only.add("STAT_RUNTIME")
            async with conn.link(2) as link:
                with pytest.raises(ParamRejectedError) as rejected:
                    await link.param_set("STAT_RUNTIME", 5)
                assert rejected.value.result == "REJECTED"
                assert rejected.value.sysid == 2
                assert "the vehicle kept STAT_RUNTIME=100" in str(rejected.value)
                with pytest.raises(LinkTimeoutError) as missing:
                    await link.param_get("NO_SUCH_PARAM")
                assert missing.value.command == "param_get(NO_SUCH_PARAM)"
                assert "no PARAM_VALUE after 5 attempts" in str(missing.value)

    run_virtual(body())


def test_params_survive_lost_requests_and_echoes(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            v.param("GF_ACTION", 1, INT32)
            peer.inbound.drop_next["PARAM_REQUEST_READ"] = 1
            peer.outbound.drop_next["PARAM_VALUE"] = 1
            async with conn.link(1) as link:
                assert await link.param_get("GF_ACTION") == 1
                peer.inbound.drop_next["PARAM_SET"] = 1
                peer.outbound.drop_next["PARAM_VALUE"] = 1
                assert await link.param_set("GF_ACTION", 3) == 3
            assert v.received["PARAM_SET"] == 2  # the dropped one is not counted by the peer

    run_virtual(body())


WAYPOINTS = [
    MissionItem.takeoff(47.3977, 8.5456, 20.0, frame=AltitudeFrame.RELATIVE_HOME),
    MissionItem.waypoint(47.3990, 8.5460, 30.0, frame=AltitudeFrame.RELATIVE_HOME),
    MissionItem.waypoint(47.3995, 8.5470, 520.0, frame=AltitudeFrame.AMSL),
    MissionItem.land(47.3995, 8.5470),
]


@pytest.mark.parametrize("autopilot", [PX4, ARDUPILOT])
def test_mission_upload(connected: Connect, autopilot: int) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=autopilot) as (conn, peer):
            async with conn.link(1) as link:
                await link.wait_until(lambda t: t.home is not None, timeout_s=3, what="home")
                await link.upload_mission(WAYPOINTS)
            got = peer.vehicles[1].missions[0]
            if autopilot == ARDUPILOT:  # seq 0 is ArduPilot's home slot
                home, got = got[0], got[1:]
                assert (home.x, home.y, home.frame) == (473977420, 85455940, 0)
            assert [it.command for it in got] == [22, 16, 16, 21]
            assert [it.frame for it in got] == [3, 3, 0, 3]
            assert (got[1].x, got[1].y, got[1].z) == (473990000, 85460000, 30.0)
            assert all(it.mission_type == 0 for it in got)

    run_virtual(body())


def test_fence_upload_and_refusal(connected: Connect) -> None:
    async def body() -> None:
        fence = [MissionItem.fence_circle(47.3977, 8.5456, 300.0)]
        fence += MissionItem.fence_polygon([(47.39, 8.54), (47.40, 8.54), (47.40, 8.55)])
        async with connected(FAST, [1, 2], autopilot=ARDUPILOT) as (conn, peer):
            await conn.link(1).upload_mission(fence, mission_type=MissionType.FENCE)
            got = peer.vehicles[1].missions[1]
            assert [it.command for it in got] == [5003, 5001, 5001, 5001]  # no home slot
            assert got[0].param1 == 300.0
            assert 1 not in peer.vehicles[2].missions  # addressed to vehicle 1 only
            peer.vehicles[2].mission_result[1] = 3  # MAV_MISSION_UNSUPPORTED
            with pytest.raises(MissionRejectedError) as info:
                await conn.link(2).upload_mission(fence, mission_type=MissionType.FENCE)
            err = info.value
            assert (err.sysid, err.result) == (2, "UNSUPPORTED")
            assert err.command == "upload_mission(FENCE, 4 items)"

    run_virtual(body())


def test_mission_upload_over_a_lossy_link(connected: Connect) -> None:
    async def body() -> None:
        items = [
            MissionItem.waypoint(47.39 + i * 1e-4, 8.54, 30.0, frame=AltitudeFrame.RELATIVE_HOME)
            for i in range(12)
        ]
        async with connected(FAST, autopilot=PX4, seed=7) as (conn, peer):
            peer.inbound.loss = peer.outbound.loss = 0.25
            await conn.link(1).upload_mission(items)
            got = peer.vehicles[1].missions[0]
            assert [it.x for it in got] == [round((47.39 + i * 1e-4) * 1e7) for i in range(12)]

    run_virtual(body(), timeout_s=60)


@pytest.mark.parametrize("px4_style", [False, True])
def test_a_lost_item_is_resent_not_restarted(connected: Connect, px4_style: bool) -> None:
    """Restarting mid-transfer would make PX4 cancel: the missing item goes out again."""

    async def body() -> None:
        async with connected(FAST, autopilot=PX4) as (conn, peer):
            v = peer.vehicles[1]
            v.cancel_on_busy_count = px4_style
            peer.inbound.drop_next["MISSION_ITEM_INT"] = 1  # the only item is lost once
            await conn.link(1).upload_mission(WAYPOINTS[:1])
            assert len(v.missions[0]) == 1
            assert v.received["MISSION_COUNT"] == 1

    run_virtual(body())


@pytest.mark.parametrize("stray_item_error", [False, True])
def test_a_lost_final_ack_restarts_the_upload(connected: Connect, stray_item_error: bool) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.error_on_stray_item = stray_item_error
            peer.outbound.drop_next["MISSION_ACK"] = 1
            fence = [MissionItem.fence_circle(47.3977, 8.5456, 250.0)]
            await conn.link(1).upload_mission(fence, mission_type=MissionType.FENCE)
            assert [it.param1 for it in v.missions[1]] == [250.0]
            assert v.received["MISSION_COUNT"] == 2  # the second upload got the ACK through

    run_virtual(body())


@pytest.mark.parametrize(("gives_up", "uploaded"), [(2, True), (99, False)])
def test_a_vehicle_that_gave_up_waiting_gets_the_upload_again(
    connected: Connect, gives_up: int, uploaded: bool
) -> None:
    """OPERATION_CANCELLED that we did not provoke: the vehicle's item timeout ran out (seen
    over a lossy radio); the upload starts over, at most mission_retries times."""

    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            v.gives_up = gives_up
            fence = [MissionItem.fence_circle(47.3977, 8.5456, 250.0)]
            upload = conn.link(1).upload_mission(fence, mission_type=MissionType.FENCE)
            if uploaded:
                await upload
                assert [it.param1 for it in v.missions[1]] == [250.0]
                assert v.received["MISSION_COUNT"] >= gives_up + 1  # + any nudge of ours
            else:
                with pytest.raises(MissionRejectedError) as info:
                    await upload
                assert info.value.result == "OPERATION_CANCELLED"
                assert v.received["MISSION_COUNT"] >= FAST.mission_retries + 1

    run_virtual(body())


def test_content_refusals_are_final_even_after_a_resend(connected: Connect) -> None:
    async def body() -> None:
        async with connected(FAST, autopilot=ARDUPILOT) as (conn, peer):
            v = peer.vehicles[1]
            peer.inbound.drop_next["MISSION_COUNT"] = 1  # forces one resend first
            v.mission_result[0] = 4  # MAV_MISSION_NO_SPACE
            with pytest.raises(MissionRejectedError) as info:
                await conn.link(1).upload_mission(WAYPOINTS)
            assert info.value.result == "NO_SPACE"

    run_virtual(body())


def test_mission_upload_to_a_silent_vehicle_times_out(connected: Connect) -> None:
    async def body() -> None:
        config = LinkConfig(mission_timeout_s=0.1, mission_retries=2)
        async with connected(config) as (conn, peer):
            peer.vehicles[1].silent = True
            with pytest.raises(LinkTimeoutError) as info:
                await conn.link(1).upload_mission(WAYPOINTS)
            assert info.value.result == "TIMEOUT"
            assert "no answer after MISSION_COUNT" in str(info.value)

    run_virtual(body())
