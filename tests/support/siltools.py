"""Helpers for the SIL tests: ``skyrelay sil`` as a child process whose output we follow,
a separate MQTT subscriber, and a check that no process of a run is left behind."""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import paho.mqtt.client as mqtt

from support import ports

REPO_ROOT = Path(__file__).resolve().parents[2]


free_port = ports.free_port
MISSIONS = REPO_ROOT / "missions"
# the demo shortened (0.8 km: two relays, a UAV at the destination and a spare), for tests
# that need a whole mission but not the demo itself (CI time)
SHORT_DEMO = REPO_ROOT / "tests" / "integration" / "missions" / "demo_short.toml"
STATE_LINE = re.compile(r"UAV (\d+) \(sysid (\d+)\): (\w+) -> (\w+)")


@dataclass
class SilRun:
    """A running ``skyrelay sil``; every output line is kept and can be waited for."""

    process: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    _new: queue.Queue[str | None] = field(default_factory=queue.Queue)

    @classmethod
    def start(cls, *args: str, cwd: Path = REPO_ROOT, pictures: bool = False) -> SilRun:
        """``skyrelay sil ARGS``; without the PNGs (1.5-2 s of CPU a run) unless asked."""
        cmd = [sys.executable, "-m", "skyrelay.cli", "sil", *args]
        if not pictures:
            cmd.append("--no-pictures")
        proc = subprocess.Popen(
            cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            stdin=subprocess.DEVNULL, start_new_session=True,
        )  # fmt: skip
        run = cls(proc)
        threading.Thread(target=run._read, daemon=True).start()
        return run

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip("\n"))
            self._new.put(line)
        self._new.put(None)

    def wait_line(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """The first line (old or new) matching ``pattern``; AssertionError at the deadline."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            for line in self.lines[seen:]:
                if m := rx.search(line):
                    return m
            seen = len(self.lines)
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no line matching {pattern!r} in {timeout_s:g} s:\n"
                                     + "\n".join(self.lines[-30:]))  # fmt: skip
            try:
                if (
                    self._new.get(timeout=min(left, 0.5)) is None
                    and self.process.poll() is not None
                ):
                    for line in self.lines[seen:]:
                        if m := rx.search(line):
                            return m
                    tail = "\n".join(self.lines[-30:])
                    raise AssertionError(
                        f"sil exited ({self.process.returncode}) before a line matching "
                        f"{pattern!r}:\n{tail}"
                    )
            except queue.Empty:
                pass

    def wait(self, timeout_s: float) -> int:
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(
                f"sil did not finish within {timeout_s:g} s:\n" + "\n".join(self.lines[-30:])
            ) from None

    def kill(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait(10)

    @property
    def output(self) -> str:
        return "\n".join(self.lines)


def processes_with(marker: str) -> list[str]:
    """Command lines of live processes that mention ``marker`` (a unique port or folder)."""
    found = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            raw = Path(f"/proc/{pid}/cmdline").read_bytes()
            state = Path(f"/proc/{pid}/stat").read_text().split(") ", 1)[1][0]
        except OSError:
            continue
        if state == "Z":
            continue
        cmd = raw.replace(b"\0", b" ").decode(errors="replace")
        if marker in cmd:
            found.append(f"{pid}: {cmd}")
    return found


def wait_gone(base_port: int, timeout_s: float = 10.0) -> None:
    """No sil, fleet or ground station of the run on ``base_port`` is alive."""
    deadline = time.monotonic() + timeout_s
    markers = (f"--base-port {base_port}", f"127.0.0.1:{base_port}")
    while left := [p for marker in markers for p in processes_with(marker)]:
        if time.monotonic() > deadline:
            raise AssertionError("processes left behind:\n" + "\n".join(left))
        time.sleep(0.05)


class Subscriber:
    """A separate MQTT client (paho, its own thread) recording every message."""

    def __init__(self, host: str, port: int, topic: str) -> None:
        self.messages: list[tuple[str, bytes, bool]] = []  # topic, payload, retained
        self._lock = threading.Condition()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.on_message = self._on_message
        self.client.on_connect = lambda c, u, f, rc, p: c.subscribe(topic, qos=1)
        self.client.connect(host, port)
        self.client.loop_start()

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self._lock:
            self.messages.append((msg.topic, bytes(msg.payload), bool(msg.retain)))
            self._lock.notify_all()

    def json(self, suffix: str) -> list[dict[str, Any]]:
        with self._lock:
            out = []
            for topic, payload, _ in self.messages:
                if topic.endswith(suffix) and payload[:1] == b"{":
                    out.append(json.loads(payload))
            return out

    def topics(self) -> set[str]:
        with self._lock:
            return {t for t, _, _ in self.messages}

    def wait_for(
        self,
        cond: Callable[[], bool],
        timeout_s: float,
        what: str,
        *,
        run: SilRun | None = None,
    ) -> None:
        """Until ``cond()``; AssertionError at the deadline or when ``run`` has exited."""
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while not cond():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"MQTT: timed out waiting for {what}")
                if run is not None and run.process.poll() is not None:
                    raise AssertionError(
                        f"MQTT: sil exited ({run.process.returncode}) before {what}:\n"
                        + "\n".join(run.lines[-30:])
                    )
                self._lock.wait(min(left, 0.2))

    def publish(self, topic: str, payload: bytes) -> None:
        self.client.publish(topic, payload, qos=1).wait_for_publish(5)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


EVENT_LINE = re.compile(r"^\[t\s+([\d.]+) s\](?: UAV (\d+))?(?: \(sysid (\d+)\))?: (.*)$")


@dataclass(frozen=True)
class Line:
    """One event line of ``skyrelay sil``'s output (mission time, UAV, kind, the rest)."""

    index: int
    time_s: float
    uav_id: int | None
    sysid: int | None
    kind: str
    text: str


def event_lines(lines: list[str]) -> list[Line]:
    """The progress printer's event lines, in order; state changes have kind ``state``
    and text ``from -> to``."""
    out = []
    for i, raw in enumerate(lines):
        m = EVENT_LINE.match(raw)
        if m is None:
            continue
        t, uav, sysid, body = m.groups()
        if re.fullmatch(r"\w+ -> \w+", body):
            kind, text = "state", body
        else:
            kind, _, text = body.partition(": ")
        out.append(
            Line(i, float(t), int(uav) if uav else None, int(sysid) if sysid else None,
                 kind, text)
        )  # fmt: skip
    return out


def heard_without_a_route(
    tlog: Path, model: Any, base_m: Any, origin: Any, *, slack_m: float
) -> tuple[int, list[str]]:
    """Every GLOBAL_POSITION_INT the ground station received, checked on its own: at
    that moment (the latest position heard of every vehicle), a chain of hops no longer
    than the radio's reach (plus ``slack_m`` for the others' positions' age) must join the
    sender to the base. Returns (positions checked, the ones that fail)."""
    import numpy as np  # noqa: PLC0415

    from ground_station.tlog import TlogReader  # noqa: PLC0415
    from planner import best_routes, geodetic_to_mission  # noqa: PLC0415

    reach = float(model.reach_m) + slack_m
    latest: dict[int, Any] = {}
    checked = 0
    bad: list[str] = []
    base = np.asarray(base_m, dtype=float)
    for rec in TlogReader(tlog, decode={"GLOBAL_POSITION_INT"}).messages({"GLOBAL_POSITION_INT"}):
        sysid = rec.sysid
        if sysid == 255 or rec.msg is None:
            continue
        m = rec.msg
        p = np.array(geodetic_to_mission(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, origin))
        latest[sysid] = p
        ids = sorted(latest)
        nodes = np.array([base, *(latest[s] for s in ids)], dtype=float)
        d = np.linalg.norm(nodes[:, None, :] - nodes[None, :, :], axis=2)
        routes = best_routes(d <= reach)
        checked += 1
        k = ids.index(sysid) + 1
        if k not in routes:
            gap = min(float(d[k, j]) for j in range(len(nodes)) if j != k)
            bad.append(f"t {rec.timestamp_s:.3f}: sysid {sysid} at {np.round(p, 1)}, nearest "
                       f"node {gap:.1f} m away")  # fmt: skip
    return checked, bad
