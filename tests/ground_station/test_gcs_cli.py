"""``skyrelay gcs``: bad input is one line and exit 2 before anything starts; runtime
faults are one line and exit 3; a mission without a geodetic origin is anchored at the
first vehicle's HOME_POSITION and lands in the fleet's own world frame."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rasterio

from ground_station import gcs_cli
from ground_station.tlog import TlogReader
from planner import GeoOrigin, geodetic_to_mission, load_mission

REPO_ROOT = Path(__file__).resolve().parents[2]
DEMO = REPO_ROOT / "missions" / "demo.toml"
# vehicle_sim's anchor for a mission frame without a geodetic origin (PX4 SITL's home)
SIM_DEFAULT_ORIGIN = GeoOrigin(47.397742, 8.545594, 0.0)


def one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    code = gcs_cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1, err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        ([str(DEMO)], "--vehicle"),
        ([str(DEMO), "--vehicle", "tcp://127.0.0.1:5760"], "TCP is not supported"),
        ([str(DEMO), "--vehicle", "udpin://0.0.0.0:99999"], "99999"),
        ([str(DEMO), "--vehicle", "udpin://0.0.0.0:14540", "--speedup", "0"], "--speedup"),
        ([str(DEMO), "--vehicle", "udpin://0.0.0.0:14540", "--speedup", "nan"], "--speedup"),
        ([str(DEMO), "--vehicle", "udpin://0.0.0.0:14540", "--mqtt", "http://x"], "mqtt://"),
        ([str(DEMO), "--vehicle", "udpin://0.0.0.0:14540", "--heartbeat-timeout", "-1"],
         "--heartbeat-timeout"),
        (["missing.toml", "--vehicle", "udpin://0.0.0.0:14540"], "missing.toml: file not found"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(
    capsys: pytest.CaptureFixture[str], argv: list[str], expected: str
) -> None:
    assert expected in one_line_error(capsys, argv)


def test_an_out_path_that_is_a_file_is_bad_input(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "file"
    out.write_text("x")
    line = one_line_error(
        capsys, [str(DEMO), "--vehicle", "udpin://0.0.0.0:14540", "--out", str(out)]
    )
    assert "is not a folder" in line


def test_a_bad_mission_key_names_file_and_key(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bad = tmp_path / "m.toml"
    bad.write_text(DEMO.read_text().replace("max_speed = 15.0", "max_speed = -1.0"))
    line = one_line_error(capsys, [str(bad), "--vehicle", "udpin://0.0.0.0:14540"])
    assert str(bad) in line
    assert "uav.max_speed" in line


def gcs(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "gcs", *args],
        capture_output=True, text=True, timeout=timeout_s, cwd=REPO_ROOT, check=False,
    )  # fmt: skip


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
    return port


@pytest.mark.integration
def test_no_vehicle_answering_is_a_runtime_fault(tmp_path: Path) -> None:
    port = free_udp_port()
    r = gcs(str(DEMO), "--vehicle", f"udpin://127.0.0.1:{port}", "--out", str(tmp_path),
            "--discovery-timeout", "0.5")  # fmt: skip
    assert r.returncode == 3, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [
        f"skyrelay gcs: heard 0 of the mission's 6 vehicles within 0.5 s (system ids: none) "
        f"on udpin://127.0.0.1:{port}"
    ]


@pytest.mark.integration
def test_an_endpoint_in_use_is_a_runtime_fault(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as busy:
        busy.bind(("127.0.0.1", 0))
        port = busy.getsockname()[1]
        r = gcs(str(DEMO), "--vehicle", f"udpin://127.0.0.1:{port}", "--out", str(tmp_path))
    assert r.returncode == 3
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert f"cannot open MAVLink endpoint udpin://127.0.0.1:{port}" in lines[0]


@pytest.mark.integration
def test_a_broker_that_does_not_answer_is_a_runtime_fault(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again below: nothing listens there
    r = gcs(str(DEMO), "--vehicle", f"udpin://127.0.0.1:{free_udp_port()}", "--out",
            str(tmp_path), "--mqtt", f"mqtt://127.0.0.1:{port}")  # fmt: skip
    assert r.returncode == 3
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert f"127.0.0.1:{port}" in lines[-1]


def write_flat_dem(path: Path, size: int = 400) -> None:
    """A GeoTIFF without a CRS: a pixel-frame DEM, so the mission has no geodetic origin."""
    yy, xx = np.mgrid[0:size, 0:size]
    heights = (100.0 + 0.02 * xx + 0.01 * yy).astype(np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=size, height=size, count=1,
                       dtype="float32") as dst:  # fmt: skip
        dst.write(heights, 1)


@pytest.mark.integration
def test_without_an_origin_the_first_home_anchors_the_frame(tmp_path: Path) -> None:
    write_flat_dem(tmp_path / "flat.tif")
    mission_path = tmp_path / "local.toml"
    mission_path.write_text(
        '[mission]\nname = "local"\n[terrain]\ndem = "flat.tif"\nframe = "pixel"\n'
        "[base]\nposition = [60.0, 60.0, 30.0]\n[target]\nposition = [260.0, 230.0, 30.0]\n"
        "[uav]\ncount = 1\naltitude = [20.0, 60.0]\n"
    )
    mission = load_mission(mission_path)
    assert mission.origin is None
    out = tmp_path / "out"
    r = subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "sil", str(mission_path), "--out", str(out),
         "--speedup", "20", "--no-pictures"],
        capture_output=True, text=True, timeout=180, cwd=REPO_ROOT, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["reached_target"]
    # where the fleet's world says the vehicle ended up is where the ground station says
    last = None
    for rec in TlogReader(out / "mission.tlog").messages({"GLOBAL_POSITION_INT"}):
        if rec.sysid == 1:
            last = rec.msg
    assert last is not None
    x, y, z = geodetic_to_mission(last.lat * 1e-7, last.lon * 1e-7, last.alt * 1e-3,
                                  SIM_DEFAULT_ORIGIN)  # fmt: skip
    actual = report["uavs"][0]["actual_position"]
    assert float(x) == pytest.approx(actual[0], abs=0.5)
    assert float(y) == pytest.approx(actual[1], abs=0.5)
    assert float(z) == pytest.approx(actual[2], abs=0.5)
    assert np.hypot(actual[0] - 260.0, actual[1] - 230.0) < 1.0
