"""``skyrelay plan`` as a user runs it: a real process through the ``skyrelay`` dispatcher."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import MISSIONS, REPO_ROOT

SCENARIO = MISSIONS / "paper_scenario1.toml"


def plan(
    *args: str, cwd: Path | None = None, timeout: float = 240
) -> subprocess.CompletedProcess[str]:
    """``skyrelay plan ARGS`` (the console script's own entry point, skyrelay.cli)."""
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "skyrelay.cli", "plan", *args],
        capture_output=True, text=True, timeout=timeout, cwd=cwd or REPO_ROOT, env=env,
        check=False, stdin=subprocess.DEVNULL,
    )  # fmt: skip


def _one_line_no_traceback(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    return lines[-1]


def test_a_paper_scenario_completes_and_writes_everything(tmp_path: Path) -> None:
    proc = plan(str(SCENARIO), "--out", str(tmp_path / "o"), "--seed", "4")
    assert proc.returncode == 0, proc.stderr
    for name in ("report.json", "report.md", "top_view.png", "convergence.png"):
        assert (tmp_path / "o" / name).is_file()
        assert str(tmp_path / "o" / name) in proc.stdout
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["seed"] == 4
    assert report["reached_target"] is True
    assert f"{report['uav_count']} UAVs" in proc.stdout
    assert "destination reached" in proc.stdout
    assert proc.stderr == ""  # not a TTY: no progress bar


def test_the_default_output_folder_is_out_mission_name(tmp_path: Path) -> None:
    proc = plan(str(SCENARIO), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "paper_scenario1" / "report.json").is_file()


def test_a_fleet_too_small_exits_1_and_says_why(tmp_path: Path) -> None:
    mission = tmp_path / "small.toml"
    text = SCENARIO.read_text().replace("count = 6", "count = 2")
    mission.write_text(text)
    proc = plan(str(mission), "--out", str(tmp_path / "o"))
    assert proc.returncode == 1, proc.stderr
    assert "fleet exhausted" in proc.stdout
    assert "NOT reached" in proc.stdout
    report = json.loads((tmp_path / "o" / "report.json").read_text())
    assert report["reached_target"] is False
    assert "fleet exhausted" in report["reason"]


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["missing.toml"], "missing.toml: file not found"),
        ([str(SCENARIO), "--seed", "-3"], "--seed"),
        ([str(SCENARIO), "--seed", "abc"], "--seed"),
        ([str(SCENARIO), "--frobnicate"], "unrecognized arguments"),
        ([], "required: mission"),
    ],
)
def test_bad_input_exits_2_with_one_line(args: list[str], expect: str) -> None:
    assert expect in _one_line_no_traceback(plan(*args))


def test_a_malformed_mission_exits_2_naming_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SCENARIO.read_text().replace("comm_range = 300.0", 'comm_range = "300"'))
    line = _one_line_no_traceback(plan(str(bad)))
    assert line.startswith(f"skyrelay plan: {bad}")
    assert "uav.comm_range" in line


def test_an_out_path_that_is_a_file_exits_2(tmp_path: Path) -> None:
    target = tmp_path / "file"
    target.write_text("x")
    assert "--out" in _one_line_no_traceback(plan(str(SCENARIO), "--out", str(target)))


def test_python_m_planner_plan_is_the_same_verb(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "planner", "plan", "nowhere.toml"],
        capture_output=True, text=True, timeout=60, cwd=tmp_path, env=env, check=False,
    )  # fmt: skip
    assert proc.returncode == 2
    assert proc.stderr.strip() == "skyrelay plan: nowhere.toml: file not found"


def test_the_demo_mission_completes_with_at_least_three_relays(tmp_path: Path) -> None:
    """The Quickstart's mission: built-in terrain, geo frame, cylinders in the way."""
    proc = plan(str(MISSIONS / "demo.toml"), "--out", str(tmp_path / "demo"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((tmp_path / "demo" / "report.json").read_text())
    relays = [u for u in report["uavs"] if u["actual_position"] != report["target_position"]]
    assert len(relays) >= 3
    assert report["constraints"]["all_links_within_range"]
    assert report["constraints"]["min_obstacle_clearance_m"] > 0.0


def test_no_pictures_writes_the_same_report_without_matplotlib(tmp_path: Path) -> None:
    with_pictures = plan(str(SCENARIO), "--out", str(tmp_path / "a"), "--seed", "3")
    assert with_pictures.returncode == 0, with_pictures.stderr
    # in one process, to see what it imported: the verb, then a look at sys.modules
    probe = (
        "import sys; from skyrelay.cli import main; "
        f"rc = main(['plan', {str(SCENARIO)!r}, '--out', {str(tmp_path / 'b')!r}, "
        "'--seed', '3', '--no-pictures']); "
        "print('matplotlib' in sys.modules); sys.exit(rc)"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    bare = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=240,
        cwd=REPO_ROOT, env=env, check=False, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert bare.returncode == 0, bare.stderr
    assert bare.stdout.strip().splitlines()[-1] == "False"
    assert "pictures:" not in bare.stdout
    assert sorted(p.name for p in (tmp_path / "b").iterdir() if not p.name.startswith(".")) == [
        "report.json",
        "report.md",
    ]
    a = (tmp_path / "a" / "report.json").read_bytes()
    assert a == (tmp_path / "b" / "report.json").read_bytes()
