"""``skyrelay replay``: byte-identical UDP delivery, pacing, filters, MQTT, bad input."""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import aiomqtt
import pytest

from ground_station.tlog import TlogReader, TlogRecord
from ground_station.tlog.replay import ReplaySchedule, ReplayWindow, log_span, replay
from ground_station.tlog.replay_cli import main
from skyrelay.signing import Signing, read_key, write_key

DEADLINE_S = 30.0
TLOG_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "tlogs"


def _expected(
    path: Path, from_s: float, to_s: float, sysids: set[int] | None = None
) -> list[bytes]:
    recs = list(TlogReader(path))
    t0 = recs[0].timestamp_us
    lo, hi = t0 + from_s * 1e6, t0 + to_s * 1e6
    return [
        r.packet
        for r in recs
        if lo <= r.timestamp_us <= hi and (sysids is None or r.sysid in sysids)
    ]


def _receive_until_exit(sock: socket.socket, proc: subprocess.Popen[str]) -> list[bytes]:
    """Datagrams until the replay process has exited and the socket has gone quiet."""
    got: list[bytes] = []
    sock.settimeout(0.2)
    deadline = time.monotonic() + DEADLINE_S
    while time.monotonic() < deadline:
        try:
            got.append(sock.recv(65536))
        except TimeoutError:
            if proc.poll() is not None:
                return got
    proc.kill()
    pytest.fail("replay did not finish within the deadline")


def _udp_listener(port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", port))
    return sock


@pytest.mark.integration
def test_replay_at_10x_delivers_byte_identical_packets_in_order(
    phoenix: Path, udp_port: int, skyrelay_env: dict[str, str]
) -> None:
    # 30 s of the real flight at 10x: about 3 s of wall time
    with _udp_listener(udp_port) as sock:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "skyrelay.cli",
                "replay",
                str(phoenix),
                "--to",
                f"udpout:127.0.0.1:{udp_port}",
                "--speed",
                "10",
                "--from",
                "100",
                "--to-time",
                "130",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=skyrelay_env,
        )
        try:
            got = _receive_until_exit(sock, proc)
            out, err = proc.communicate(timeout=DEADLINE_S)
        finally:
            proc.kill()
            proc.wait()
    expected = _expected(phoenix, 100, 130)
    assert proc.returncode == 0, err
    assert len(expected) > 1500
    assert got == expected
    assert f"replayed {len(expected)} packets" in out
    assert "at 10x" in out


class VirtualClock:
    """Time that passes only when the replay sleeps."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.sleeps = 0

    def now(self) -> float:
        return self.t

    async def sleep_until(self, t: float) -> None:
        self.sleeps += 1
        self.t = max(self.t, t)


def test_pacing_at_10x_on_a_virtual_clock(phoenix: Path) -> None:
    clock = VirtualClock()
    sent: list[tuple[float, TlogRecord]] = []
    summary = asyncio.run(
        replay(phoenix, [lambda r: sent.append((clock.now(), r))], speed=10, clock=clock)
    )
    recs = list(TlogReader(phoenix))
    assert [r.packet for _, r in sent] == [r.packet for r in recs]  # the whole flight, in order
    t0 = recs[0].timestamp_us
    offsets = []
    running = 0.0
    prev = t0
    for r in recs:  # recorded pace: offsets from the first record, never going back
        running += max(0, r.timestamp_us - prev)
        prev = r.timestamp_us
        offsets.append(running * 1e-6 / 10)
    assert [s - 1000.0 for s, _ in sent] == pytest.approx(offsets, abs=1e-9)
    span = log_span(phoenix)
    assert span is not None
    assert summary.wall_s == pytest.approx(span.duration_s / 10, rel=1e-3)
    assert summary.packets_sent == len(recs) == 29_475
    assert clock.sleeps > 1000


def test_schedule_clamps_gaps_and_backward_jumps() -> None:
    s = ReplaySchedule(2.0, max_gap_s=5.0)
    t0 = 1_000_000_000_000
    due = [s.due_s(t0 + d) for d in (0, 1_000_000, 500_000, 3_600_000_000, 3_601_000_000)]
    # +1 s -> 0.5 s; a step back waits nothing; an hour's silence counts as 5 s; then +1 s
    assert due == pytest.approx([0.0, 0.5, 0.5, 3.0, 3.5])
    fast = ReplaySchedule(math.inf)
    assert [fast.due_s(t0 + d) for d in (0, 10**9)] == [0.0, 0.0]
    assert fast.log_elapsed_s == 60.0  # the default max_gap_s cut the 1000 s silence
    with pytest.raises(ValueError, match="speed must be positive"):
        ReplaySchedule(0)


def test_time_window_and_sysid_filter(phoenix: Path) -> None:
    sent: list[bytes] = []
    window = ReplayWindow(from_s=200, to_s=260, sysids=frozenset({255}))
    summary = asyncio.run(
        replay(phoenix, [lambda r: sent.append(r.packet)], speed=math.inf, window=window)
    )
    assert sent == _expected(phoenix, 200, 260, {255})
    assert sent, "the GCS (255) talks during that minute"
    assert summary.packets_sent == len(sent)
    assert summary.outside_window + summary.other_sysids + len(sent) == 29_475


def test_damaged_log_replays_what_survives(badcrc: Path) -> None:
    sent: list[bytes] = []
    summary = asyncio.run(replay(badcrc, [lambda r: sent.append(r.packet)], speed=math.inf))
    assert len(sent) == 50_136
    assert summary.stats.bad_crc == 1_967
    assert summary.skipped == 1_967


@pytest.mark.integration
def test_udpin_waits_for_a_peer_then_sends_to_it(
    phoenix: Path, udp_port: int, skyrelay_env: dict[str, str]
) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "skyrelay.cli",
            "replay",
            str(phoenix),
            "--to",
            f"udpin://127.0.0.1:{udp_port}",
            "--speed",
            "max",
            "--to-time",
            "20",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=skyrelay_env,
    )
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
            gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            gcs.bind(("127.0.0.1", 0))
            gcs.settimeout(0.1)
            first = None
            deadline = time.monotonic() + DEADLINE_S
            while first is None and time.monotonic() < deadline:
                gcs.sendto(b"hello", ("127.0.0.1", udp_port))  # as a GCS heartbeat would
                with contextlib.suppress(TimeoutError):
                    first = gcs.recv(65536)
            assert first is not None, "no packet came back"
            got = [first, *_receive_until_exit(gcs, proc)]
        _, err = proc.communicate(timeout=DEADLINE_S)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 0, err
    expected = _expected(phoenix, 0, 20)
    assert got == expected


@pytest.mark.integration
def test_replay_to_mqtt_shows_the_vehicle_state(
    phoenix: Path, mosquitto: Any, skyrelay_env: dict[str, str]
) -> None:
    root = "skyrelay/phoenix"

    async def scenario() -> tuple[list[aiomqtt.Message], list[aiomqtt.Message], str]:
        live: list[aiomqtt.Message] = []
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            await client.subscribe(f"{root}/#", qos=1)

            async def pump() -> None:
                async for m in client.messages:
                    live.append(m)

            task = asyncio.create_task(pump())
            proc = await asyncio.create_subprocess_exec(
                sys.executable,
                "-m",
                "skyrelay.cli",
                "replay",
                str(phoenix),
                "--mqtt",
                mosquitto.url,
                "--name",
                "phoenix",
                "--speed",
                "max",
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                env=skyrelay_env,
            )
            out, err = await asyncio.wait_for(proc.communicate(), DEADLINE_S)
            assert proc.returncode == 0, err.decode()

            async def settled() -> None:
                offline = (f"{root}/status", b"offline")
                while offline not in [(m.topic.value, m.payload) for m in live]:  # noqa: ASYNC110
                    await asyncio.sleep(0.02)  # the subscriber's list has no event to wait on

            await asyncio.wait_for(settled(), DEADLINE_S)
            task.cancel()
        # a dashboard that connects after the replay still sees the vehicle
        retained: list[aiomqtt.Message] = []
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as late:
            await late.subscribe(f"{root}/vehicles/+/state")

            async def first() -> None:
                async for m in late.messages:
                    retained.append(m)
                    return

            await asyncio.wait_for(first(), DEADLINE_S)
        return live, retained, out.decode()

    live, retained, out = asyncio.run(scenario())
    assert [m.topic.value for m in retained] == [f"{root}/vehicles/1/state"]
    assert retained[0].retain
    state = json.loads(retained[0].payload)
    # the last state of the real flight (shared/data/README.md: UBC, ArduCopter quad)
    assert state["sysid"] == 1
    assert (state["autopilot"], state["vehicle_type"]) == ("ardupilot", "quadrotor")
    assert state["lat_deg"] == pytest.approx(49.257, abs=0.01)
    assert state["lon_deg"] == pytest.approx(-123.243, abs=0.01)
    assert state["mode"] in {"STABILIZE", "AUTO", "LOITER"}
    assert 24 <= state["radio_rssi"] <= 148
    events = [json.loads(m.payload) for m in live if m.topic.value == f"{root}/events"]
    assert [e["seq"] for e in events] == list(range(1, len(events) + 1))
    kinds = {e["kind"] for e in events}
    assert {"mode", "armed", "disarmed", "statustext"} <= kinds
    texts = [e["text"] for e in events if e["kind"] == "statustext"]
    assert len(texts) == 51  # STATUSTEXT: 49 from the vehicle, 2 from the GCS
    assert "MQTT: 1 vehicles" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["missing.tlog", "--to", "udpout:127.0.0.1:9"], "missing.tlog: no such file"),
        (["{tlog}"], "nothing to replay to"),
        (["{tlog}", "--to", "tcp:1.2.3.4:5"], "TCP is not supported"),
        (["{tlog}", "--to", "udpout:host"], "missing port"),
        (["{tlog}", "--to", "udpout:h:9", "--speed", "fast"], "not a number or 'max'"),
        (["{tlog}", "--to", "udpout:h:9", "--speed", "0"], "must be positive"),
        (["{tlog}", "--to", "udpout:h:9", "--from", "-3"], "is not a time"),
        (["{tlog}", "--to", "udpout:h:9", "--from", "1:2:3:4"], "is not a time"),
        (["{tlog}", "--to", "udpout:h:9", "--from", "50", "--to-time", "10"], "must be after"),
        (["{tlog}", "--to", "udpout:h:9", "--sysid", "300"], "within 1..255"),
        (["{tlog}", "--mqtt", "http://broker"], "scheme must be mqtt://"),
        (["{tlog}", "--to", "udpout:127.0.0.1:9", "--dialect", "nope"], "unknown MAVLink dialect"),
        (["{empty}", "--to", "udpout:127.0.0.1:9"], "no MAVLink records"),
        (["{tlog}", "--to", "udpout:h:9", "--mission", "nope.toml"], "file not found"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(
    args: list[str], message: str, phoenix: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    argv = [a.format(tlog=phoenix, empty=empty) for a in args]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert err.startswith("skyrelay replay: ")
    assert message in err


def test_unreachable_broker_is_exit_3(phoenix: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [str(phoenix), "--mqtt", "mqtt://127.0.0.1:1", "--mqtt-wait", "0.5"]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "mqtt://127.0.0.1:1 not reachable within 0.5 s" in err
    assert err.count("\n") == 1, err


@pytest.mark.integration
@pytest.mark.slow
def test_mavproxy_watches_a_replay(
    phoenix: Path, udp_port: int, tmp_path: Path, skyrelay_env: dict[str, str]
) -> None:
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    assert mavproxy.is_file(), "MAVProxy is installed by ./dev (pip install --no-deps MAVProxy)"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-u",
            str(mavproxy),
            f"--master=udpin:127.0.0.1:{udp_port}",
            "--non-interactive",
            "--nowait",
            "--default-modules=",
            f"--state-basedir={tmp_path}",
            f"--logfile={tmp_path / 'mavproxy.tlog'}",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=tmp_path,
    )
    lines: list[str] = []

    def read_until(marker: str) -> None:
        assert proc.stdout is not None
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                pytest.fail(f"MAVProxy exited before {marker!r}: {lines}")
            lines.append(line.rstrip())
            if marker in line:
                return
        pytest.fail(f"MAVProxy never printed {marker!r}: {lines}")

    try:
        read_until("Telemetry log:")  # its UDP socket is bound by now
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "skyrelay.cli",
                "replay",
                str(phoenix),
                "--to",
                f"udpout:127.0.0.1:{udp_port}",
                "--speed",
                "20",
                "--from",
                "140",
                "--to-time",
                "200",
            ],
            capture_output=True,
            text=True,
            env=skyrelay_env,
            timeout=DEADLINE_S,
            check=False,
        )
        assert done.returncode == 0, done.stderr
        read_until("Flight plan received")  # the vehicle's STATUSTEXT at 192.5 s
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    text = "\n".join(lines)
    assert "Detected vehicle 1:1" in text
    assert "Mode STABILIZE" in text
    assert "LOITER>" in text  # MAVProxy's prompt follows the vehicle's mode
    assert "AUTO>" in text
    assert "AP: Failsafe: Terrain data missing" in text
    # what MAVProxy logged from the vehicle and its GCS is what we sent, byte for byte and
    # in order (its buffered log may lack the last packets when it is stopped; a loaded
    # machine may overflow its UDP socket now and then: a datagram lost, never altered)
    theirs = [
        r.packet
        for r in TlogReader(tmp_path / "mavproxy.tlog")
        if (r.sysid, r.compid) != (255, 230)  # MAVProxy's own heartbeats
    ]
    sent = _expected(phoenix, 140, 200)
    assert len(theirs) > len(sent) // 2
    rest = iter(enumerate(sent))
    last = -1
    for packet in theirs:
        last = next((i for i, p in rest if p == packet), None)
        assert last is not None, "MAVProxy logged a packet we did not send, or out of order"
    assert len(theirs) >= 0.95 * (last + 1)


@pytest.mark.integration
def test_replay_with_a_key_signs_every_packet_anew(
    udp_port: int, skyrelay_env: dict[str, str], tmp_path: Path
) -> None:
    """A real (unsigned, MAVLink 2) ArduSub log played to a ground station that believes
    only signed frames: every packet arrives signed with the key, its content as
    recorded (MAVLink 1 cannot be signed and would go as it was)."""
    log = TLOG_DIR / "ardusub_small.tlog"
    assert log.is_file(), f"test data missing: {log}"
    write_key(tmp_path / "key")
    key = read_key(tmp_path / "key")
    with _udp_listener(udp_port) as sock:
        proc = subprocess.Popen(
            [sys.executable, "-m", "skyrelay.cli", "replay", str(log), "--to",
             f"udpout:127.0.0.1:{udp_port}", "--speed", "max", "--from", "100", "--to-time",
             "103", "--signing-key", str(tmp_path / "key")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=skyrelay_env,
        )  # fmt: skip
        try:
            got = _receive_until_exit(sock, proc)
            _, err = proc.communicate(timeout=DEADLINE_S)
        finally:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    expected = _expected(log, 100, 103)
    assert len(got) == len(expected) > 300
    checker = Signing(key)
    v2 = 0
    for sent, recorded in zip(got, expected, strict=True):
        if recorded[0] != 0xFD:
            assert sent == recorded
            continue
        v2 += 1
        assert checker.check(sent, sent[5], sent[6], sent[7]) is None
        assert sent[:2] == recorded[:2]
        assert sent[3:-15] == recorded[3:-2]  # the same header (but the flag) and payload
    assert v2 > 300
    assert checker.accepted == v2


def test_what_the_ground_station_refused_is_never_replayed_nor_signed(tmp_path: Path) -> None:
    """A tlog with a spoofed frame marked refused and a frame signed with another key:
    replay leaves out the first; re-signing with our key never makes the second
    believable (it goes as it was)."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: PLC0415

    from ground_station.links import wire  # noqa: PLC0415
    from ground_station.tlog import TlogWriter  # noqa: PLC0415
    from ground_station.tlog.refused import RefusedMarks  # noqa: PLC0415
    from ground_station.tlog.sinks import UdpSink  # noqa: PLC0415

    key, other = bytes(range(32)), bytes(range(1, 33))
    hb = mavlink.MAVLink_heartbeat_message(2, 12, 0x81, 0, 4, 3)
    plain = hb.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    foreign_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    foreign_mav.signing.secret_key, foreign_mav.signing.sign_outgoing = other, True
    foreign = hb.pack(foreign_mav)
    spoof = hb.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    tlog = tmp_path / "mission.tlog"
    marks = RefusedMarks(tlog)
    with TlogWriter(tlog) as writer:
        t = 1_766_000_000_000_000
        writer.write(plain, t)
        marks.add(writer.bytes_written)
        writer.write(spoof, t + 1000)
        writer.write(foreign, t + 2000)
    marks.close()
    sent: list[TlogRecord] = []
    summary = asyncio.run(replay(tlog, [sent.append], speed=math.inf, clock=VirtualClock()))
    assert [r.packet for r in sent] == [plain, foreign]
    assert summary.refused == 1

    class Capture:
        def __init__(self) -> None:
            self.out: list[bytes] = []

        def sendto(self, data: bytes, *addr: object) -> None:
            self.out.append(data)

    capture = Capture()
    # a unit test of the sink's choice: a capturing transport in place of the socket
    sink = UdpSink(None, capture, None, ("127.0.0.1", 1), Signing(key, unix_clock=time.time))  # type: ignore[arg-type]
    for rec in sent:
        sink(rec)
    resigned, as_was = capture.out
    assert Signing(key).verifies(resigned)
    assert wire.parse(resigned, unsign=True) == wire.parse(plain)
    assert as_was == foreign
