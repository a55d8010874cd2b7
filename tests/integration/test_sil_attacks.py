"""Issue 12's attacks, scripted from outside: a second process on loopback sends a fake
fleet, redirect HEARTBEATs and spoofed telemetry at the ground station while ``skyrelay
sil`` flies the short demo, once trusting pinned addresses and the explicit fleet (SIL's
1..N) and once with MAVLink 2 signing. Either way the attacker is sent no setpoint and no
command, the state published on MQTT never shows its position or mode, no vehicle is
lost, and the mission completes."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from support.attacker import FAKE_SYSIDS, SPOOF_LAT_DEG, SPOOF_MODE
from support.siltools import REPO_ROOT, SHORT_DEMO, SilRun, Subscriber, free_port, wait_gone

from ground_station.links.flavours import mode_name
from ground_station.tlog import TlogReader
from skyrelay.signing import Signing, is_signed, read_key, write_key

pytestmark = [pytest.mark.integration]

RUN_S = 300.0
VICTIM = 3  # a relay of the short demo (sysids 1..4)


@pytest.mark.parametrize("signed", [False, True], ids=["pinned", "signed"])
def test_the_attacks_change_nothing(tmp_path: Path, mosquitto: Any, signed: bool) -> None:
    base = free_port(block=4)
    received = tmp_path / "attacker.json"
    attacker = subprocess.Popen(
        [sys.executable, "-m", "support.attacker", "--victim-port", str(base + VICTIM - 1),
         "--fleet-port", str(base), "--sysid", str(VICTIM), "--out", str(received)],
        cwd=REPO_ROOT / "tests",
    )  # fmt: skip
    key = []
    if signed:
        write_key(tmp_path / "key")
        key = ["--signing-key", str(tmp_path / "key")]
    sub = Subscriber(mosquitto.host, mosquitto.port, "skyrelay/demo-short/#")
    run = SilRun.start(str(SHORT_DEMO), "--out", str(tmp_path / "out"), "--base-port",
                       str(base), "--direct", "--mqtt", mosquitto.url, *key)  # fmt: skip
    try:
        run.wait_line(r"airborne", RUN_S)  # the fleet is known and flying: now the attack
        attacker.send_signal(signal.SIGUSR1)
        code = run.wait(RUN_S)
    finally:
        run.kill()
        attacker.terminate()
        attacker.wait(10)
        sub.close()
    assert code == 0, run.output
    assert "mission complete" in run.output
    got = json.loads(received.read_text())
    sent_to_attacker = {k: n for k, n in got.items() if k.startswith(("SET_POSITION", "COMMAND"))}
    assert sent_to_attacker == {}, f"the attacker received {got}"
    states = [s for s in sub.json("/state") if s.get("sysid") == VICTIM]
    assert states
    assert all(abs((s["lat_deg"] or 0.0) - SPOOF_LAT_DEG) > 1.0 for s in states)
    spoofed_mode = mode_name(12, 2, 0x81, SPOOF_MODE)
    assert all(s.get("mode") != spoofed_mode for s in states)
    events = sub.json("/events")
    assert not [e for e in events if "lost" in e["kind"]], "a vehicle was lost"
    suspected = [e for e in events if e["kind"] == "spoof_suspected"]
    if signed:  # a frame without the key is refused before it claims anything
        assert suspected == []
    else:
        assert suspected
        assert {e["sysid"] for e in suspected} == {VICTIM}
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert (report["status"], report["fleet_size"]) == ("complete", 4)
    assert all(u["state"] != "lost" for u in report["uavs"])
    if signed:
        _every_frame_signed_but_the_attackers(tmp_path)
    else:
        _the_report_leaves_out_what_was_refused(tmp_path, spoofed_mode)
    wait_gone(base)


def _every_frame_signed_but_the_attackers(tmp_path: Path) -> None:
    """The tlog holds every frame both ways; all are signed with the key except the
    attacker's (refused, kept as received), and ``report --signing-key`` counts just those."""
    tlog = tmp_path / "out" / "mission.tlog"
    signing = Signing(read_key(tmp_path / "key"))
    directions: Counter[str] = Counter()
    unsigned = 0
    for rec in TlogReader(tlog):
        if is_signed(rec.packet):
            assert signing.check(rec.packet, rec.sysid, rec.compid, rec.msgid) is None
            directions["out" if rec.sysid == 255 else "in"] += 1
        else:
            unsigned += 1
            attacker = rec.sysid in FAKE_SYSIDS or rec.sysid == VICTIM
            assert attacker, f"an unsigned frame from sysid {rec.sysid}"
    assert directions["out"] > 1000
    assert directions["in"] > 1000
    assert unsigned > 0
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay", "report", str(tlog), "--signing-key",
         str(tmp_path / "key"), "--out", str(tmp_path / "report")],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (f"{unsigned} bad ({unsigned} unsigned, 0 bad signature, 0 replayed)"
            in done.stdout), done.stdout  # fmt: skip


def _the_report_leaves_out_what_was_refused(tmp_path: Path, spoofed_mode: str) -> None:
    """Without a key the tlog cannot tell a spoof by its bytes: the ground station's marks
    (mission.tlog.refused) do, and ``skyrelay report`` leaves those frames out."""
    tlog = tmp_path / "out" / "mission.tlog"
    marks = (tmp_path / "out" / "mission.tlog.refused").read_text().split()
    assert len(marks) > 10
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay", "report", str(tlog), "--out", str(tmp_path / "rep")],
        capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert report["refused_when_recorded"] == len(marks)
    victim = next(v for v in report["vehicles"] if v["sysid"] == VICTIM)
    assert spoofed_mode not in {m["mode"] for m in victim["modes"]}
    assert victim["home"] is None or abs(victim["home"]["lat_deg"] - SPOOF_LAT_DEG) > 1.0
