"""``skyrelay gcs --real`` never arms from a recording: a real ArduCopter flight (the Phoenix
tlog of ../shared/data, sysid 1) replayed with ``skyrelay replay`` into the ground
station's port is refused at the link check -- played at its recorded pace it looks alive
but answers nothing, played faster its time_boot_ms outruns our clock, played all at once
the stream is old and frozen by the time the checks look -- and nothing is sent to it."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from support.gcs_real_kit import (
    REPO_ROOT,
    TEST_MISSIONS,
    arm_commands,
    finish_gcs,
    gcs_command,
    sent_types,
    start_gcs,
    table_rows,
    wait_bound,
)
from support.siltools import free_port

from ground_station.tlog import TlogReader

pytestmark = [pytest.mark.integration, pytest.mark.heavy]

PHOENIX = REPO_ROOT.parent / "shared" / "data" / "tlogs" / "phoenix_2018-09-17_16-44-06.tlog"
ONE = TEST_MISSIONS / "demo_one.toml"  # the demo for one vehicle: the tlog has one


@pytest.mark.parametrize(
    ("replay", "says"),
    [
        (("--speed", "1"), r"no answer to our request .*: a recording, or a link that only "),
        (("--speed", "4"), r"time_boot_ms ran [3-5]\.\d\dx our clock: a recording played at "),
        (("--speed", "max", "--to-time", "70"), r"stream is frozen|stale past"),
    ],
    ids=["recorded-pace", "four-times-faster", "all-at-once"],
)
def test_a_replayed_tlog_is_refused_before_arming(
    tmp_path: Path, replay: tuple[str, ...], says: str
) -> None:
    assert PHOENIX.is_file(), f"test data missing: {PHOENIX}"
    port = free_port(socket.SOCK_DGRAM)
    # the real vehicles' pace: the ground station's clock is the wall clock
    gcs = start_gcs(gcs_command(ONE, tmp_path, f"udpin://127.0.0.1:{port}",
                                extra=("--real", "--yes"), speedup=1.0))  # fmt: skip
    player = None
    try:
        wait_bound(port)
        player = subprocess.Popen(
            [sys.executable, "-m", "skyrelay.cli", "replay", str(PHOENIX), "--to",
             f"udpout://127.0.0.1:{port}", "--from", "60", "--sysid", "1", *replay],
            cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        done = finish_gcs(gcs, 90)
    finally:
        if gcs.poll() is None:
            os.killpg(gcs.pid, signal.SIGKILL)
            gcs.wait(10)
        if player is not None and player.poll() is None:
            os.killpg(player.pid, signal.SIGTERM)
            player.wait(10)
    assert done.returncode == 2, done.stdout[-3000:] + done.stderr
    line = done.stderr.strip()
    assert "\n" not in line
    assert line.startswith("skyrelay gcs: pre-flight check failed: sysid 1: link: "), line
    assert re.search(says, line), line
    rows = table_rows(done.stdout)
    assert rows[(1, "link")][0] == "FAIL"
    assert rows[(1, "autopilot")] == ("ok", "ArduPilot, quadrotor, STABILIZE, disarmed")
    # nothing is written to a recording: no arming, no parameter, no fence (the replay
    # sends only the vehicle's packets, so every packet of system 255 in the log is ours)
    tlog = tmp_path / "mission.tlog"
    assert arm_commands(tlog) == []
    assert sent_types(tlog, {"PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT"}) == []
    heard = {rec.sysid for rec in TlogReader(tlog) if rec.sysid != 255}
    assert 1 in heard  # the recording did reach the ground station
