"""``skyrelay gcs --backend mavsdk``: the links through MAVSDK-Python (its native binding,
real MAVSDK on the ground station's socket) fly a whole mission (the shortened demo:
two relays, a UAV at the destination and a spare) against the PX4-flavour fleet,
pre-flight checks included (``--real``: parameters through MAVSDK's Param plugin, the
geofence through MissionRaw, arming through Action).

Sped up so far that MAVSDK's own 20 Hz (wall) setpoint resend would be 2 Hz of simulated
time, far below the 10 Hz checked here: the link's repeater has to keep the stream. Not
further: PX4 leaves OFFBOARD after COM_OF_LOSS_T (1 s) without a setpoint, 100 ms of wall
time at 10x, a stall a loaded 2-core machine may give either process.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from support.gcs_real_kit import (
    TEST_MISSIONS,
    Fleet,
    arm_commands,
    gcs_command,
    run_gcs,
    sent_types,
    table_rows,
)
from support.tlog_check import check_tlog

pytestmark = [pytest.mark.integration, pytest.mark.slow, pytest.mark.heavy]

DEMO = TEST_MISSIONS / "demo_short.toml"  # the whole demo: 30 s more of wall time alone
PX4_COM_OF_LOSS_T_S = 1.0  # vehicle_sim's default, as PX4's
SPEEDUP = 10.0


def test_the_mavsdk_backend_flies_the_demo_against_px4(tmp_path: Path) -> None:
    fleet = Fleet.start(DEMO, 4, flavor="px4", speedup=SPEEDUP)
    try:
        extra = ("--backend", "mavsdk", "--real", "--yes")
        url = f"udpin://127.0.0.1:{fleet.base_port}"
        cmd = gcs_command(DEMO, tmp_path, url, extra=extra, speedup=SPEEDUP)
        done = run_gcs(cmd, 300)
        status = fleet.status()
    finally:
        fleet.stop()
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr
    assert "mission complete: the chain reaches the destination" in done.stdout
    rows = table_rows(done.stdout)
    assert {s for s, _ in rows} == {1, 2, 3, 4}
    assert all(result == "ok" for result, _ in rows.values()), rows
    tlog = tmp_path / "mission.tlog"
    assert {m.target_system for m in arm_commands(tlog)} >= {1, 2, 3}
    fences = [m for m in sent_types(tlog, {"MISSION_COUNT"}) if m.mission_type == 1]
    assert {m.target_system for m in fences} == {1, 2, 3, 4}
    assert not any(v["crashed"] for v in status)
    # every airborne vehicle's setpoints at >= 10 Hz of simulated time, never a gap
    # PX4 would leave OFFBOARD for
    check = check_tlog(tlog)
    assert not check.stats.damaged
    assert len(check.streams) == 4
    for stream in check.streams.values():
        assert stream.time_ratio == pytest.approx(SPEEDUP, rel=0.02)
        assert stream.rate_hz >= 10.0, stream
        assert stream.max_gap_s < PX4_COM_OF_LOSS_T_S, stream
