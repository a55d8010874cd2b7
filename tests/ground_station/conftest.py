"""Fixtures for the ground-station tests: the real tlogs and pymavlink's view of them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
TLOG_DIR = REPO_ROOT.parent / "shared" / "data" / "tlogs"
TLOGS = sorted(TLOG_DIR.glob("*.tlog"))
PHOENIX = TLOG_DIR / "phoenix_2018-09-17_16-44-06.tlog"
BADCRC = TLOG_DIR / "ardusub_2023-04-18_11-03-34_badcrc.tlog"

# pymavlink's mavutil switches a process-wide dialect (and sets MAVLINK20 in os.environ)
# on the first MAVLink 2 byte it sees, so the reference runs in a fresh interpreter per
# file: its answer then cannot depend on test order, nor leak into other tests. It runs
# with MAVLINK20=1, i.e. pymavlink's MAVLink 2 dialect modules, which is what mavutil
# switches to by itself on a MAVLink 2 log and what our reader decodes with: on a
# MAVLink 1 log the v1.0 modules would leave out the extension fields (counts by type
# are the same either way).
_MAVUTIL_SCRIPT = r"""
import collections, hashlib, json, sys
from pymavlink import mavutil
conn = mavutil.mavlink_connection(sys.argv[1])
types = collections.Counter()
bad = collections.Counter()
records = hashlib.sha256()
fields = hashlib.sha256()
while (msg := conn.recv_msg()) is not None:
    kind = msg.get_type()
    if kind == "BAD_DATA":
        bad["crc" if "invalid MAVLink CRC" in msg.reason else msg.reason] += 1
        continue
    types[kind] += 1
    records.update(int(round(msg._timestamp * 1e6)).to_bytes(8, "big") + bytes(msg.get_msgbuf()))
    fields.update(repr(sorted(msg.to_dict().items())).encode())
print(json.dumps({"types": types, "bad": bad, "records_sha256": records.hexdigest(),
                  "fields_sha256": fields.hexdigest()}))
"""


@cache
def mavutil_reference(path: Path) -> dict[str, Any]:
    """Counts by type, BAD_DATA by reason, digests of records and decoded fields."""
    env = {**os.environ, "MAVLINK20": "1"}
    out = subprocess.run(
        [sys.executable, "-c", _MAVUTIL_SCRIPT, str(path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
        env=env,
    )
    result: dict[str, Any] = json.loads(out.stdout)
    return result


@pytest.fixture
def phoenix() -> Path:
    """The real ArduCopter flight (MAVLink 1, RADIO_STATUS) of shared/data/README.md."""
    assert PHOENIX.is_file(), f"test data missing: {PHOENIX}"
    return PHOENIX


@pytest.fixture
def badcrc() -> Path:
    """The ArduSub log with 1,967 bad-CRC frames."""
    assert BADCRC.is_file(), f"test data missing: {BADCRC}"
    return BADCRC


@pytest.fixture
def all_tlogs() -> list[Path]:
    return list(TLOGS)


@pytest.fixture
def mavutil_ref() -> Callable[[Path], dict[str, Any]]:
    return mavutil_reference


@pytest.fixture(params=TLOGS, ids=[p.stem for p in TLOGS])
def tlog_path(request: pytest.FixtureRequest) -> Path:
    path: Path = request.param
    assert path.is_file(), f"test data missing: {path} (see DESIGN.md 'Data')"
    return path


@pytest.fixture
def skyrelay_env() -> dict[str, str]:
    """Environment for child processes that import the repository's packages."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO_ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env
