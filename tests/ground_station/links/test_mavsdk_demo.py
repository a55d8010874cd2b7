"""The demo mission flown by the live executor over MAVSDK links (``--backend mavsdk``).

The same wiring as ``GcsApp`` (one connection per vehicle URL on the mission clock, a
tlog sink, discovery, the ``MissionExecutor``), with ``MavsdkConnection`` in place of
``MavlinkConnection``, against ``skyrelay sim --flavor px4 --mission missions/demo.toml``
sped up so far that MAVSDK's own 20 Hz (wall) setpoint resend would be 2 Hz of simulated
time, far below the 10 Hz checked here: the link's repeater has to keep the stream.

Not further: every vehicle timer shrinks in wall time with the speedup. PX4 leaves
OFFBOARD after COM_OF_LOSS_T (1 s) without a setpoint, which at 20x is a 50 ms stall of
either process, routine on a loaded 2-core machine. The speedup is derived from the stall
this test must survive.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest
from fleet import SimFleet
from link_peer import free_udp_block, run

from ground_station.executor.app import TlogSink
from ground_station.executor.clock import ScaledClock
from ground_station.executor.executor import MissionExecutor, Outcome
from ground_station.executor.fleet import FleetVehicle, discover
from ground_station.executor.tlog_check import check_tlog
from ground_station.links import LinkConfig, MavsdkConnection, MavsdkLink
from ground_station.tlog import TlogWriter
from planner import load_mission

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[3]
DEMO = REPO / "missions" / "demo.toml"
PX4_COM_OF_LOSS_T_S = 1.0  # vehicle_sim's default, as PX4's
STALL_WALL_S = 0.1  # how long a process on a loaded 2-core machine may stall, survived
SPEEDUP = PX4_COM_OF_LOSS_T_S / STALL_WALL_S  # 10x


async def fly_demo(
    base_port: int, count: int, tlog_path: Path
) -> tuple[Outcome, list[FleetVehicle]]:
    mission = load_mission(DEMO)
    clock = ScaledClock(SPEEDUP)
    config = LinkConfig().for_speedup(SPEEDUP)
    writer = TlogWriter(tlog_path)
    sink = TlogSink(writer)
    try:
        async with contextlib.AsyncExitStack() as stack:
            conns = [
                await stack.enter_async_context(
                    MavsdkConnection(
                        f"udpin://127.0.0.1:{base_port + i}",
                        config=config,
                        packet_sink=sink,
                        clock=clock.now,
                    )
                )
                for i in range(count)
            ]
            found = await discover(conns, mission.uav.count, timeout_s=30.0)
            vehicles = []
            for d in found:
                link = await stack.enter_async_context(conns[d.endpoint_index].link(d.sysid))
                assert isinstance(link, MavsdkLink)
                vehicles.append(FleetVehicle(d.sysid, link, str(conns[d.endpoint_index].endpoint)))
            outcome = await MissionExecutor(mission, vehicles, clock).run()
            # every command and setpoint went through MAVSDK
            assert all(getattr(c, "bridge", c).packets_out > 0 for c in conns)
            return outcome, vehicles
    finally:
        writer.close(fsync=True)


def test_the_demo_mission_completes_over_mavsdk_at_speedup_10(tmp_path: Path) -> None:
    mission = load_mission(DEMO)
    count = mission.uav.count
    fleet = SimFleet(count, "px4", free_udp_block(count), tmp_path, SPEEDUP,
                     ("--mission", str(DEMO)), home=None)  # fmt: skip
    fleet.start()
    tlog = tmp_path / "mission.tlog"
    try:
        outcome, vehicles = run(fly_demo(fleet.base_port, count, tlog), timeout_s=400)
    finally:
        fleet.stop()
    assert outcome.status == "complete", (outcome, fleet.log()[-3000:])
    assert outcome.exit_code == 0
    assert not [v for v in vehicles if v.lost]
    check = check_tlog(tlog)
    assert not check.stats.damaged
    assert len(check.streams) == count
    for stream in check.streams.values():
        assert stream.time_ratio == pytest.approx(SPEEDUP, rel=0.02)
        assert stream.rate_hz >= 10.0, stream  # simulated Hz, as the pymavlink link gives
        assert stream.max_gap_s < PX4_COM_OF_LOSS_T_S, stream
