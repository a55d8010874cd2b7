"""Every verb's bad input and runtime faults: the right exit code (2 bad input, 3 a fault
at run time) and one line on stderr, prefixed ``skyrelay VERB:``, naming the value."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from skyrelay.cli import EXIT_BROKEN_PIPE

REPO_ROOT = Path(__file__).resolve().parents[1]
DEMO = str(REPO_ROOT / "missions" / "demo.toml")
TLOG = str(REPO_ROOT.parent / "shared" / "data" / "tlogs" / "ardusub_small.tlog")
UNWRITABLE = "/proc/skyrelay/out"  # not even root creates a folder there
VEHICLE = "udpin://127.0.0.1:24931"


def _cases(tmp: Path) -> list[tuple[str, list[str], int, str]]:
    (tmp / "garbage.pem").write_text("not a certificate\n")
    (tmp / "bad.toml").write_text("x = 1\n")
    (tmp / "a_file").write_text("")
    bad, file_ = str(tmp / "bad.toml"), str(tmp / "a_file")
    (tmp / "study.toml").write_text(f'[study]\nname = "s"\nmission = "{DEMO}"\n')
    return [
        # --out that cannot be created, or is a file
        ("gcs", [DEMO, "--out", UNWRITABLE, "--vehicle", VEHICLE], 3, f"--out {UNWRITABLE}"),
        ("gcs", [DEMO, "--out", file_, "--vehicle", VEHICLE], 2, "not a folder"),
        ("sil", [DEMO, "--out", UNWRITABLE], 3, UNWRITABLE),
        ("sil", [DEMO, "--out", file_], 2, "not a folder"),
        ("plan", [DEMO, "--out", UNWRITABLE], 3, UNWRITABLE),
        ("report", [TLOG, "--out", UNWRITABLE], 3, UNWRITABLE),
        ("report", [TLOG, "--out", file_], 2, "not a folder"),
        (
            "netem",
            [
                DEMO,
                "--count",
                "2",
                "--vehicles",
                VEHICLE,
                "--gcs",
                "udpout://127.0.0.1:24932",
                "--stats",
                str(tmp),
            ],
            2,
            "is a folder",
        ),
        # numbers out of range
        ("sim", ["--seed", "-1", "--count", "1"], 2, "--seed"),
        ("replay", [TLOG, "--mqtt", "mqtt://127.0.0.1", "--mqtt-wait", "-1"], 2, "--mqtt-wait"),
        ("replay", [TLOG, "--to", "udpout:127.0.0.1:24933", "--from", "99:99:99"], 2, "99:99:99"),
        ("sil", [DEMO, "--start-time", "5"], 2, "--start-time"),
        # endpoints and URLs
        ("sim", ["--host", "", "--count", "1"], 2, "--host"),
        ("gcs", [DEMO, "--vehicle", VEHICLE, "--vehicle", VEHICLE], 2, "--vehicle"),
        (
            "gcs",
            [DEMO, "--vehicle", VEHICLE, "--mqtt", "mqtts://127.0.0.1?ca=/nonexistent.pem"],
            2,
            "ca=/nonexistent.pem: no such file",
        ),
        (
            "gcs",
            [DEMO, "--vehicle", VEHICLE, "--mqtt", f"mqtts://127.0.0.1?ca={tmp}"],
            2,
            "not a file",
        ),
        (
            "gcs",
            [DEMO, "--vehicle", VEHICLE, "--mqtt", f"mqtts://127.0.0.1?ca={tmp}/garbage.pem"],
            2,
            "not a PEM certificate bundle",
        ),
        ("sil", [DEMO, "--mqtt", "mqtts://127.0.0.1?ca="], 2, "ca= names no file"),
        ("replay", [TLOG, "--mqtt", "mqtt://:s3cret@127.0.0.1"], 2, "a password needs a user"),
        # a bad mission: the verb's prefix, then the file and what is wrong
        ("gcs", [bad, "--vehicle", VEHICLE], 2, f"{bad}: terrain"),
        ("sil", [bad], 2, f"{bad}: terrain"),
        (
            "netem",
            [bad, "--count", "2", "--vehicles", VEHICLE, "--gcs", "udpout://127.0.0.1:24932"],
            2,
            f"{bad}: terrain",
        ),
        ("plan", [bad], 2, f"{bad}: terrain"),
        # skyrelay sweep: a study file, its folder, its options
        ("sweep", [str(tmp / "study.toml"), "--out", UNWRITABLE], 3, f"--out {UNWRITABLE}"),
        ("sweep", [str(tmp / "study.toml"), "--out", file_], 2, "not a folder"),
        ("sweep", [bad], 2, f"{bad}: study: required key is missing"),
        ("sweep", [str(tmp / "study.toml"), "--workers", "0"], 2, "--workers"),
        ("sweep", ["--summarise", str(tmp)], 2, "no sweep there"),
    ]


CASE_IDS = [f"{i:02d}" for i in range(28)]


@pytest.mark.parametrize("index", range(len(CASE_IDS)), ids=CASE_IDS)
def test_one_line_and_the_right_code(index: int, tmp_path: Path) -> None:
    cases = _cases(tmp_path)
    assert len(cases) == len(CASE_IDS)
    verb, args, code, says = cases[index]
    done = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", verb, *args],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=60,
        stdin=subprocess.DEVNULL,
        check=False,
    )
    lines = done.stderr.strip().splitlines()
    assert done.returncode == code, (verb, args, done.returncode, done.stderr[-2000:])
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith(f"skyrelay {verb}: "), lines[0]
    assert says in lines[0], lines[0]
    assert "s3cret" not in done.stderr  # a password is never echoed


def test_a_reader_that_closes_stdout_ends_the_command_quietly() -> None:
    # ``skyrelay --help | head -1``: head may close the pipe before we print; no traceback
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "skyrelay.cli", "--help"],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        os.close(write_end)
    assert done.returncode == EXIT_BROKEN_PIPE
    assert done.stderr == ""
