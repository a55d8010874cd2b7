"""Malformed mission files: exit code 2, one line on stderr naming file, key and reason."""

from __future__ import annotations

from pathlib import Path

import pytest

from planner import MissionError, load_mission, parse_mission_text
from skyrelay import cli

GOOD = """
[mission]
name = "tiny"
seed = 3

[terrain]
dem = "builtin:jacksboro"

[base]
position = [16400.0, 3300.0, 50.0]

[target]
position = [17250.0, 4150.0, 100.0]

[[obstacles]]
center = [16650.0, 3600.0]
radius = 40.0

[uav]
count = 6
altitude = [60.0, 150.0]
"""


def _edit(old: str, new: str) -> str:
    assert old in GOOD, old
    return GOOD.replace(old, new, 1)


# (case id, file text or None for "no file", the key the message must name, a word of the reason)
MALFORMED: list[tuple[str, str | None, str, str]] = [
    ("missing-file", None, "", "file not found"),
    ("not-toml", "[mission\nname = 1", "", "not valid TOML"),
    ("not-utf8", "\udcff", "", "UTF-8"),
    ("unknown-table", GOOD + "\n[radar]\nrange = 3\n", "radar", "unknown key"),
    ("unknown-key", _edit("seed = 3", "seed = 3\nsed = 4"), "mission.sed", "unknown key"),
    ("seed-type", _edit("seed = 3", 'seed = "three"'), "mission.seed", "integer"),
    ("name-chars", _edit('name = "tiny"', 'name = "a b/c"'), "mission.name", "pattern"),
    ("no-terrain", GOOD.replace('[terrain]\ndem = "builtin:jacksboro"', ""), "terrain", "missing"),
    ("dem-missing", _edit("builtin:jacksboro", "no_such_dem.tif"), "terrain.dem", "not found"),
    ("dem-builtin", _edit("builtin:jacksboro", "builtin:atlantis"), "terrain.dem", "built-in"),
    (
        "frame",
        _edit('dem = "builtin:jacksboro"', 'dem = "builtin:jacksboro"\nframe = "polar"'),
        "terrain.frame",
        "pixel",
    ),
    (
        "spacing",
        _edit('dem = "builtin:jacksboro"', 'dem = "builtin:jacksboro"\ngrid_spacing_m = -5'),
        "terrain.grid_spacing_m",
        "greater than 0",
    ),
    ("base-short", _edit("[16400.0, 3300.0, 50.0]", "[16400.0, 3300.0]"), "base.position", "3"),
    ("base-type", _edit("[16400.0, 3300.0, 50.0]", '"here"'), "base.position", "list"),
    (
        "base-outside",
        _edit("[16400.0, 3300.0, 50.0]", "[-500.0, 3300.0, 50.0]"),
        "base.position",
        "outside the DEM",
    ),
    (
        "target-in-obstacle",
        _edit("[17250.0, 4150.0, 100.0]", "[16660.0, 3610.0, 100.0]"),
        "target.position",
        "inside obstacles[0]",
    ),
    (
        "agl-negative",
        _edit("[17250.0, 4150.0, 100.0]", "[17250.0, 4150.0, -1.0]"),
        "target.position",
        ">= 0",
    ),
    (
        "radius-zero",
        _edit("radius = 40.0", "radius = 0.0"),
        "obstacles[0].radius",
        "greater than 0",
    ),
    (
        "obstacle-key",
        _edit("radius = 40.0", "radius = 40.0\nradios = 3"),
        "obstacles[0].radios",
        "unknown key",
    ),
    ("count-range", _edit("count = 6", "count = 0"), "uav.count", "greater than or equal to 1"),
    ("count-float", _edit("count = 6", "count = 6.5"), "uav.count", "integer"),
    ("altitude-inverted", _edit("[60.0, 150.0]", "[150.0, 60.0]"), "uav.altitude", "inverted"),
    (
        "comm-below-sense",
        GOOD.replace("count = 6", "count = 6\ncomm_range = 40.0"),
        "uav.sense_range",
        "below comm_range",
    ),
    (
        "speed-string",
        GOOD.replace("count = 6", 'count = 6\nmax_speed = "15"'),
        "uav.max_speed",
        "number",
    ),
    ("pso-weights", GOOD + "\n[pso]\nweights = [10.0, 1.0]\n", "pso.weights", "4"),
    ("pso-damping", GOOD + "\n[pso]\ninertia_damping = 1.5\n", "pso.inertia_damping", "1"),
    (
        "behavior-controller",
        GOOD + '\n[behavior]\ncontroller = "magic"\n',
        "behavior.controller",
        "safe",
    ),
    ("behavior-nan", GOOD + "\n[behavior]\nb_ath = nan\n", "behavior.b_ath", "finite"),
    ("sim-dt", GOOD + "\n[simulation]\ndt = 0\n", "simulation.dt", "greater than 0"),
    ("radio-model", GOOD + '\n[radio]\nmodel = "friis"\n', "radio.model", "log_distance"),
    ("radio-step", GOOD + "\n[radio]\nlos_step_m = 0.0\n", "radio.los_step_m", "greater than 0"),
    ("radio-key", GOOD + "\n[radio]\nrange_m = 300.0\n", "radio.range_m", "unknown key"),
    ("radio-los-type", GOOD + '\n[radio]\nline_of_sight = "yes"\n', "radio.line_of_sight", "bool"),
    ("pso-los-type", GOOD + "\n[pso]\nline_of_sight = 1\n", "pso.line_of_sight", "bool"),
    (
        "same-point",
        _edit("[17250.0, 4150.0, 100.0]", "[16400.0, 3300.0, 100.0]"),
        "target.position",
        "same point",
    ),
]


def _write(tmp_path: Path, case: str, text: str | None) -> Path:
    path = tmp_path / f"{case}.toml"
    if text == "\udcff":
        path.write_bytes(GOOD.encode() + b"\n# \xff\xfe\n")
    elif text is not None:
        path.write_text(text)
    return path


def test_the_good_file_loads(tmp_path: Path) -> None:
    mission = load_mission(_write(tmp_path, "good", GOOD))
    assert mission.name == "tiny"
    assert mission.seed == 3
    assert mission.uav.altitude == [60.0, 150.0]
    assert len(mission.obstacles) == 1
    assert mission.base_m[2] > mission.base_agl[2]  # z is AMSL: ground height added


@pytest.mark.parametrize(
    ("case", "text", "key", "reason"), MALFORMED, ids=[m[0] for m in MALFORMED]
)
def test_load_mission_names_file_key_and_reason(
    tmp_path: Path, case: str, text: str | None, key: str, reason: str
) -> None:
    path = _write(tmp_path, case, text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    if key:
        assert info.value.key == key, message
    assert reason.lower() in message.lower(), message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("case", "text", "key", "reason"), MALFORMED, ids=[m[0] for m in MALFORMED]
)
def test_cli_exits_2_with_one_line(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    *,
    case: str,
    text: str | None,
    key: str,
    reason: str,
) -> None:
    # the console script's own function, in this process (a process per file would cost
    # the suite 50 s of imports; tests/test_cli_errors.py runs `plan` on a bad file as a
    # process, as every verb)
    path = _write(tmp_path, case, text)
    code = cli.main(["plan", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith("skyrelay plan: "), lines[0]
    assert str(path) in lines[0]
    assert key in lines[0]
    assert reason.lower() in lines[0].lower()
    assert not (tmp_path / "o").exists()  # nothing written for a bad mission


def test_parse_text_only_validates() -> None:
    spec = parse_mission_text(GOOD)
    assert spec.terrain.dem == "builtin:jacksboro"
    assert spec.pso.population == 100  # the paper's default
