"""``skyrelay gcs --backend mavsdk``: the links through MAVSDK-Python (its native binding,
real MAVSDK on the ground station's socket) fly the demo against the PX4-flavour fleet,
pre-flight checks included (``--real``: parameters through MAVSDK's Param plugin, the
geofence through MissionRaw, arming through Action)."""

from __future__ import annotations

from pathlib import Path

import pytest
from gcs_real_kit import MISSIONS, Fleet, arm_commands, gcs_command, run_gcs, sent_types, table_rows

pytestmark = [pytest.mark.integration, pytest.mark.slow]

DEMO = MISSIONS / "demo.toml"
# PX4's OFFBOARD loss (COM_OF_LOSS_T 1 s of mission time) is 100 ms of wall time at 10x:
# what a loaded 2-core machine may stall a process for (the links tests' choice too)
SPEEDUP = 10.0


def test_the_mavsdk_backend_flies_the_demo_against_px4(tmp_path: Path) -> None:
    fleet = Fleet.start(DEMO, 6, flavor="px4", speedup=SPEEDUP)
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
    assert {s for s, _ in rows} == {1, 2, 3, 4, 5, 6}
    assert all(result == "ok" for result, _ in rows.values()), rows
    tlog = tmp_path / "mission.tlog"
    assert {m.target_system for m in arm_commands(tlog)} >= {1, 2, 3, 4, 5}
    fences = [m for m in sent_types(tlog, {"MISSION_COUNT"}) if m.mission_type == 1]
    assert {m.target_system for m in fences} == {1, 2, 3, 4, 5, 6}
    assert not any(v["crashed"] for v in status)
