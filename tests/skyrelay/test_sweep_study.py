"""Study files: what they accept, and the one-line ``FILE: KEY: REASON`` for what not."""

from __future__ import annotations

from pathlib import Path

import pytest

from skyrelay.sweep.study import (
    ENDPOINTS_AXIS,
    OBSTACLE_FIELD_AXIS,
    StudyError,
    load_study,
)

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
DEMO = MISSIONS / "demo.toml"


def write(tmp_path: Path, body: str, mission: Path = DEMO) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(f'[study]\nname = "s"\nmission = "{mission}"\n{body}', encoding="utf-8")
    return path


def test_dotted_axes_ranges_and_scenarios_become_axes_in_order(tmp_path: Path) -> None:
    study = load_study(
        write(
            tmp_path,
            """
seed = 3
replicates = 2
[axes]
uav.comm_range = [250.0, 300.0]
mission.seed = {range = [1, 9], step = 4}
behavior.controller = ["safe", "paper"]
[scenarios.obstacles]
fields = 3
count = 2
radius = [10.0, 20.0]
[scenarios.endpoints]
pairs = 2
distance = 900.0
""",
        )
    )
    assert [(a.key, a.values) for a in study.axes] == [
        ("uav.comm_range", (250.0, 300.0)),
        ("mission.seed", (1, 5, 9)),
        ("behavior.controller", ("safe", "paper")),
        (OBSTACLE_FIELD_AXIS, (0, 1, 2)),
        (ENDPOINTS_AXIS, (0, 1)),
    ]
    assert study.run_count == 2 * 3 * 2 * 3 * 2 * 2
    assert study.seed == 3
    assert study.axes[0].numeric
    assert not study.axes[2].numeric
    assert "events" in study.metrics


def test_the_committed_studies_load() -> None:
    for path in sorted((MISSIONS / "studies").glob("*.toml")):
        study = load_study(path)
        assert study.run_count > 0, path


@pytest.mark.parametrize(
    ("body", "key", "reason"),
    [
        ("[axes]\nuav.comm_range = 250.0\n", "axes.uav.comm_range", "a list of values"),
        ("[axes]\nuav.comm_range = []\n", "axes.uav.comm_range", "no values"),
        ("[axes]\nuav.comm_range = [250.0, 250.0]\n", "axes.uav.comm_range", "listed twice"),
        ("[axes]\nuav.comm_range = [[1, 2]]\n", "axes.uav.comm_range", "numbers, strings"),
        ("[axes]\nmission.seed = {range = [5, 1]}\n", "axes.mission.seed.range", "below first"),
        ("[axes]\nmission.seed = {range = [1, 5], by = 2}\n", "axes.mission.seed.by",
         "unknown key"),
        ("[axes]\nmission.seed = {range = [1.0, 5]}\n", "axes.mission.seed.range", "integers"),
        ("kind = \"sil\"\n", "study.kind", "not built yet"),
        ("replicates = 0\n", "study.replicates", "greater than or equal to 1"),
        ("metrics = [\"speed\"]\n", "study.metrics.0", "Input should be"),
        ("colour = 1\n", "study.colour", "unknown key"),
        ("[scenarios.obstacles]\nfields = 1\ncount = 1\nradius = [9.0, 3.0]\n",
         "scenarios.obstacles.radius", "inverted"),
        ("[scenarios.endpoints]\npairs = 1\ndistance = 10.0\n[axes]\nbase.position = [1]\n",
         "axes.base.position", "set by [scenarios.endpoints]"),
        ("[axes]\nscenario.endpoints = [1]\n", "axes.scenario.endpoints", "index axes"),
    ],
)  # fmt: skip
def test_bad_values_name_the_file_the_key_and_the_reason(
    tmp_path: Path, body: str, key: str, reason: str
) -> None:
    path = write(tmp_path, body)
    with pytest.raises(StudyError) as err:
        load_study(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: {key}: "), text
    assert reason in text


def test_a_missing_or_bad_base_mission_is_the_study_key(tmp_path: Path) -> None:
    with pytest.raises(StudyError, match=r"study\.mission: .*nowhere\.toml"):
        load_study(write(tmp_path, "", tmp_path / "nowhere.toml"))
    bad = tmp_path / "bad.toml"
    bad.write_text("[mission]\nname = 1\n", encoding="utf-8")
    with pytest.raises(StudyError, match=r"study\.mission: .*bad\.toml: "):
        load_study(write(tmp_path, "", bad))


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"[study\n", "not valid TOML"), (b"\xff\xfe", "not UTF-8")],
)
def test_unreadable_files_are_one_line(tmp_path: Path, content: bytes, reason: str) -> None:
    path = tmp_path / "s.toml"
    path.write_bytes(content)
    with pytest.raises(StudyError, match=reason):
        load_study(path)
    with pytest.raises(StudyError, match="file not found"):
        load_study(tmp_path / "absent.toml")
