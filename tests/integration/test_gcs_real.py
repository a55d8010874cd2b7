"""``skyrelay gcs --real`` against a simulated fleet over real UDP: every pre-flight failure
is refused with exit code 2 naming the vehicle and the check before anything is armed
(checked from the vehicles' own state and from what the ground station sent), a fleet
that passes flies the demo to the end, and the confirmation is asked on the terminal.
The fleet and the ground station run in lockstep (a rehearsal of the real-vehicle path on
the virtual clock: the checks see the same fleet whatever the machine's load)."""

from __future__ import annotations

import os
import pty
import re
import select
import signal
import subprocess
import time
from pathlib import Path

import pytest
from support.gcs_real_kit import (
    MISSIONS,
    REPO_ROOT,
    Fleet,
    arm_commands,
    gcs_command,
    run_gcs,
    sent_types,
    table_rows,
)

from vehicle_sim.streams import STREAM_NAMES

pytestmark = [pytest.mark.integration]

DEMO = MISSIONS / "demo.toml"
CHECKS = ("link", "streams", "autopilot", "gps", "battery", "health", "home", "terrain",
          "failsafe", "geofence")  # fmt: skip


def assert_nothing_armed(fleet: Fleet, tlog: Path) -> None:
    for v in fleet.status():
        assert not v["armed"], v
        assert v["on_ground"], v
    assert arm_commands(tlog) == []


@pytest.mark.parametrize(
    ("fault", "flavor", "check"),
    [
        ("no-gps@2", "px4", "gps"),
        ("no-gps@5", "ardupilot", "gps"),
        ("low-battery@3", "ardupilot", "battery"),
        ("low-battery@1", "px4", "battery"),
        ("no-fence@4", "px4", "geofence"),
        ("no-fence@6", "ardupilot", "geofence"),
        ("fs-gcs-off@5", "ardupilot", "failsafe"),
        ("fs-gcs-off@2", "px4", "failsafe"),
        ("fs-gcs-land@4", "px4", "failsafe"),  # a relay would land over the disaster area
    ],
)
def test_a_failed_check_is_refused_before_anything_is_armed(
    tmp_path: Path, fault: str, flavor: str, check: str
) -> None:
    sysid = int(fault.split("@")[1])
    fleet = Fleet.start(DEMO, 6, "--fault", fault, flavor=flavor, lockstep=True)
    try:
        url = f"udpin://127.0.0.1:{fleet.base_port}"
        done = run_gcs(
            gcs_command(DEMO, tmp_path, url, extra=("--real", "--yes"), clock=fleet.clock_port), 90
        )
        assert done.returncode == 2, done.stdout[-3000:] + done.stderr
        # one line on stderr naming the vehicle and the check
        lines = done.stderr.strip().splitlines()
        assert len(lines) == 1, done.stderr
        assert lines[0].startswith(
            f"skyrelay gcs: pre-flight check failed: sysid {sysid}: {check}: "
        ), lines[0]
        rows = table_rows(done.stdout)
        assert {s for s, _ in rows} == {1, 2, 3, 4, 5, 6}
        assert {c for _, c in rows} == set(CHECKS)
        assert rows[(sysid, check)][0] == "FAIL", rows[(sysid, check)]
        for other in {1, 2, 3, 4, 5, 6} - {sysid}:
            assert all(rows[(other, c)][0] == "ok" for c in CHECKS), [
                (c, rows[(other, c)]) for c in CHECKS
            ]
        assert_nothing_armed(fleet, tmp_path / "mission.tlog")
    finally:
        fleet.stop()


# every stream an ArduPilot vehicle of ours has, off: ArduCopter's factory SRn_* = 0, where
# only HEARTBEAT (and TIMESYNC) go out until a ground station asks (seen on ArduCopter 4.6 SITL)
SILENT = tuple(f"--rate={name}=0" for name in STREAM_NAMES)


def refused_by_the_gate(
    fleet: Fleet, out: Path, sysid: int, check: str, *extra: str
) -> dict[tuple[int, str], tuple[str, str]]:
    """``gcs --real --yes`` against ``fleet``: exit 2 on one line naming ``sysid`` and
    ``check``, nothing armed; -> the pre-flight table."""
    url = f"udpin://127.0.0.1:{fleet.base_port}"
    flags = ("--real", "--yes", *extra)
    done = run_gcs(gcs_command(DEMO, out, url, extra=flags, clock=fleet.clock_port), 90)
    assert done.returncode == 2, done.stdout[-3000:] + done.stderr
    said = f"skyrelay gcs: pre-flight check failed: sysid {sysid}: {check}"
    assert done.stderr.startswith(said), done.stderr
    assert_nothing_armed(fleet, out / "mission.tlog")
    return table_rows(done.stdout)


def test_a_silent_autopilot_is_asked_for_its_streams_before_the_checks(tmp_path: Path) -> None:
    # vehicle 2 has no fence support, so the gate refuses (exit 2) after its table, before
    # anything is armed; the others pass every check on what they were asked to send
    fleet = Fleet.start(DEMO, 6, *SILENT, "--fault", "no-fence@2", flavor="ardupilot",
                        lockstep=True)  # fmt: skip
    try:
        rows = refused_by_the_gate(fleet, tmp_path, 2, "geofence")
        for sysid in range(1, 7):  # the table says what was asked for and what came
            result, detail = rows[(sysid, "streams")]
            assert result == "ok", detail
            assert "GLOBAL_POSITION_INT 10.0/10" in detail
            assert "BATTERY_STATUS" in detail
        for sysid in (1, 3, 4, 5, 6):
            assert all(rows[(sysid, c)][0] == "ok" for c in CHECKS), [
                (sysid, c, rows[(sysid, c)]) for c in CHECKS
            ]
        asked = {(m.target_system, int(m.param1)) for m in sent_types(
            tmp_path / "mission.tlog", {"COMMAND_LONG"}) if m.command == 511}  # fmt: skip
        for sysid in range(1, 7):
            for name in ("GLOBAL_POSITION_INT", "SYS_STATUS", "GPS_RAW_INT", "BATTERY_STATUS"):
                assert (sysid, STREAM_NAMES[name]) in asked, (sysid, name)
    finally:
        fleet.stop()


def test_the_failsafe_row_says_what_a_lost_gcs_means_and_landing_in_place_can_be_accepted(
    tmp_path: Path,
) -> None:
    # vehicle 3 lands where it is on GCS loss (FS_GCS_ENABLE 5): accepted by the operator;
    # vehicle 5 has no GPS, so the gate still refuses (exit 2) before anything is armed
    fleet = Fleet.start(DEMO, 6, "--fault", "fs-gcs-land@3", "--fault", "no-gps@5",
                        flavor="ardupilot", lockstep=True)  # fmt: skip
    try:
        rows = refused_by_the_gate(fleet, tmp_path, 5, "gps", "--accept-landing-in-place")
        result, detail = rows[(3, "failsafe")]
        assert result == "ok", detail
        assert detail.startswith("on GCS loss this vehicle will: land where it is after 5 s")
        for sysid in (1, 2, 4, 6):
            result, detail = rows[(sysid, "failsafe")]
            assert result == "ok", detail
            assert detail.startswith("on GCS loss this vehicle will: RTL at 15 m after 5 s")
    finally:
        fleet.stop()


def test_an_autopilot_refusing_set_message_interval_is_asked_by_request_data_stream(
    tmp_path: Path,
) -> None:
    # silent, and SET_MESSAGE_INTERVAL answered UNSUPPORTED: the ground station asks for
    # ArduCopter's REQUEST_DATA_STREAM groups instead, and the checks pass on what came;
    # vehicle 2 has no fence support, so the gate still refuses before anything is armed
    fleet = Fleet.start(DEMO, 6, *SILENT, "--fault", "no-message-interval", "--fault",
                        "no-fence@2", flavor="ardupilot", lockstep=True)  # fmt: skip
    try:
        rows = refused_by_the_gate(fleet, tmp_path, 2, "geofence")
        for sysid in range(1, 7):
            _, detail = rows[(sysid, "streams")]
            came = re.search(r"GLOBAL_POSITION_INT (\d+\.\d)/10\b", detail)
            assert came is not None, detail
            assert float(came.group(1)) >= 8.0, detail  # the group's 10 Hz came
            assert "by REQUEST_DATA_STREAM: GLOBAL_POSITION_INT (6), SYS_STATUS (2)" in detail
        for sysid in (1, 3, 4, 5, 6):
            failed = [(c, rows[(sysid, c)]) for c in CHECKS if rows[(sysid, c)][0] == "FAIL"]
            assert failed == [], (sysid, failed)
        sent = sent_types(tmp_path / "mission.tlog", {"REQUEST_DATA_STREAM"})
        groups = {(m.target_system, m.req_stream_id, m.req_message_rate) for m in sent}
        for sysid in range(1, 7):
            assert {(sysid, 6, 10), (sysid, 2, 1), (sysid, 12, 2)} <= groups, sorted(groups)
    finally:
        fleet.stop()


def test_one_url_per_vehicle_is_checked_the_same_way(tmp_path: Path) -> None:
    fleet = Fleet.start(DEMO, 6, "--fault", "low-battery@4", flavor="ardupilot",
                        shared_port=False, lockstep=True)  # fmt: skip
    try:
        urls = [f"udpin://127.0.0.1:{fleet.base_port + k}" for k in range(6)]
        done = run_gcs(
            gcs_command(DEMO, tmp_path, *urls, extra=("--real", "--yes"), clock=fleet.clock_port),
            90,
        )
        assert done.returncode == 2, done.stdout[-3000:] + done.stderr
        assert done.stderr.startswith(
            "skyrelay gcs: pre-flight check failed: sysid 4: battery: 10 %"
        )
        rows = table_rows(done.stdout)
        assert {s for s, _ in rows} == {1, 2, 3, 4, 5, 6}
        assert_nothing_armed(fleet, tmp_path / "mission.tlog")
    finally:
        fleet.stop()


def test_a_fleet_that_passes_flies_the_demo_to_the_end(tmp_path: Path) -> None:
    # the vehicles enforce the mission's fence (GF_MAX_VER_DIST, GF_MAX_HOR_DIST from
    # home) for the whole flight; ArduPilot's FENCE_* get the same in the multiplexer test
    fleet = Fleet.start(DEMO, 6, flavor="px4", lockstep=True)
    try:
        url = f"udpin://127.0.0.1:{fleet.base_port}"
        done = run_gcs(
            gcs_command(DEMO, tmp_path, url, extra=("--real", "--yes"), clock=fleet.clock_port), 240
        )
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr
        assert "mission complete: the chain reaches the destination" in done.stdout
        rows = table_rows(done.stdout)
        assert len(rows) == 6 * len(CHECKS)
        assert all(result == "ok" for result, _ in rows.values()), rows
        for sysid in range(1, 7):
            assert "GF_MAX_VER_DIST 0->" in rows[(sysid, "geofence")][1]
            assert "GF_MAX_HOR_DIST 0->" in rows[(sysid, "geofence")][1]
            assert "offset" in rows[(sysid, "terrain")][1]
        tlog = tmp_path / "mission.tlog"
        # the geofence went up over the FENCE mission protocol, one circle per vehicle
        fences = [m for m in sent_types(tlog, {"MISSION_COUNT"}) if m.mission_type == 1]
        assert {m.target_system for m in fences} == {1, 2, 3, 4, 5, 6}
        assert all(m.count == 1 for m in fences)
        circles = [m for m in sent_types(tlog, {"MISSION_ITEM_INT"}) if m.mission_type == 1]
        assert circles
        assert all(m.command == 5003 for m in circles)
        assert len(arm_commands(tlog)) >= 6
        # no breach of the fence (the link-loss failsafe may be on: the gcs has gone)
        assert not any({"fence", "geofence"} & set(v["failsafes"]) for v in fleet.status())
    finally:
        fleet.stop()


@pytest.mark.parametrize(
    ("reply", "says"),
    [("no", "not confirmed; nothing was armed"),
     ("SIGINT", "stopped by the operator before arming; nothing was armed")],
)  # fmt: skip
def test_the_operator_is_asked_and_no_means_nothing_is_armed(
    tmp_path: Path, reply: str, says: str
) -> None:
    fleet = Fleet.start(DEMO, 6, lockstep=True)
    master, slave = pty.openpty()
    try:
        url = f"udpin://127.0.0.1:{fleet.base_port}"
        cmd = gcs_command(DEMO, tmp_path, url, extra=("--real",), clock=fleet.clock_port)
        proc = subprocess.Popen(
            cmd, cwd=REPO_ROOT, stdin=slave, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            start_new_session=True,
        )  # fmt: skip
        os.close(slave)
        slave = -1
        assert proc.stdout is not None
        seen = b""
        deadline = time.monotonic() + 60
        while b"Type yes to go on: " not in seen:
            assert proc.poll() is None, seen.decode()[-3000:]
            assert time.monotonic() < deadline, seen.decode()[-3000:]
            ready, _, _ = select.select([proc.stdout], [], [], 0.5)
            if ready:
                seen += os.read(proc.stdout.fileno(), 65536)
        assert b"Arm and fly 6 vehicles for real (demo)?" in seen
        assert_nothing_armed(fleet, tmp_path / "mission.tlog")  # while it waits
        if reply == "SIGINT":
            proc.send_signal(signal.SIGINT)  # Ctrl-C while it waits for the answer
        else:
            os.write(master, reply.encode() + b"\n")
        rest, err = proc.communicate(timeout=30)
        assert proc.returncode == 1, (seen + rest).decode()[-3000:] + err.decode()
        assert err.decode().strip().splitlines()[-1] == f"skyrelay gcs: {says}"
        assert_nothing_armed(fleet, tmp_path / "mission.tlog")
    finally:
        os.close(master)
        if slave >= 0:
            os.close(slave)
        fleet.stop()


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (("--real",), "--real asks for a confirmation on the terminal"),
        (("--yes",), "--yes: only with --real"),
        (("--accept-landing-in-place",), "--accept-landing-in-place: only with --real"),
        (("--real", "--backend", "dronekit"), "--backend: invalid choice"),
    ],
)
def test_real_mode_options_are_checked_before_anything_starts(
    tmp_path: Path, extra: tuple[str, ...], says: str
) -> None:
    done = run_gcs(gcs_command(DEMO, tmp_path, "udpin://127.0.0.1:9", extra=extra), 30)
    assert done.returncode == 2, done.stdout + done.stderr
    assert done.stdout == ""
    assert len(done.stderr.strip().splitlines()) == 1
    assert says in done.stderr
    assert not (tmp_path / "mission.tlog").exists()
