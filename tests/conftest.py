"""Fixtures shared by every test package: paths, free loopback ports, a real broker.

Package-specific fixtures live in each test folder's own conftest.py.
"""

from __future__ import annotations

import contextlib
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from hypothesis import settings
from support import ports

REPO_ROOT = Path(__file__).resolve().parents[1]


def pytest_configure(config: pytest.Config) -> None:
    # SIGTERM (e.g. from `timeout`) would end pytest without running fixture teardowns and
    # leave the vehicles, brokers and ground stations the tests started running; as an
    # interrupt, pytest stops them on the way out.
    def _interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, _interrupt)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    # ./dev test distributes with xdist's loadgroup: the tests of a module that share a
    # module- or class-scoped fixture (a 20-plan batch, a fleet) form one group and run on
    # one worker, so that the fixture is computed once; every other test goes to whichever
    # worker is free (a module's long tests no longer queue behind each other).
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        scopes = {d.scope for defs in info.name2fixturedefs.values() for d in defs}
        if scopes & {"module", "class", "package"}:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


# No per-example deadline: the suite runs beside other work (xdist workers, idle priority),
# where a slow example says nothing about the code under test.
settings.register_profile("skyrelay", deadline=None)
settings.load_profile("skyrelay")

SHARED_DATA = REPO_ROOT.parent / "shared" / "data"
MISSIONS = REPO_ROOT / "missions"

free_port = ports.free_port  # fixtures below and older imports of tests.conftest


@pytest.fixture
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data`` next to the repository: real DEMs and tlogs (never copied in)."""
    assert SHARED_DATA.is_dir(), f"test data missing: {SHARED_DATA} (see DESIGN.md 'Data')"
    return SHARED_DATA


@pytest.fixture
def udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@pytest.fixture
def tcp_port() -> int:
    return free_port(socket.SOCK_STREAM)


@dataclass
class Broker:
    """A Mosquitto process of our own on a free port; tests may stop and restart it."""

    workdir: Path
    port: int = field(default_factory=lambda: free_port(socket.SOCK_STREAM))
    host: str = "127.0.0.1"
    extra_config: str = ""
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"mqtt://{self.host}:{self.port}"

    def start(self) -> None:
        exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
        conf = self.workdir / "mosquitto.conf"
        conf.write_text(
            f"listener {self.port} {self.host}\nallow_anonymous true\npersistence false\n"
            + self.extra_config
        )
        log = (self.workdir / "mosquitto.log").open("ab")
        self.process = subprocess.Popen([exe, "-c", str(conf)], stdout=log, stderr=log)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(
                    f"mosquitto exited: {(self.workdir / 'mosquitto.log').read_text()}"
                )
            with (
                contextlib.suppress(OSError),
                socket.create_connection((self.host, self.port), 0.2),
            ):
                return
            time.sleep(0.05)
        raise RuntimeError("mosquitto did not start listening within 10 s")

    def stop(self) -> None:
        if self.process and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
        self.process = None


@pytest.fixture
def mosquitto(tmp_path: Path) -> Iterator[Broker]:
    """A fresh broker for this test only; stopped at the end whatever happens."""
    broker = Broker(tmp_path)
    broker.start()
    try:
        yield broker
    finally:
        broker.stop()
