"""A study's runs: seeds, ids, overrides and generated scenarios, all checked before a run."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from planner.mission import load_mission
from skyrelay.sweep.expand import REPLICATE, build_run_mission, expand
from skyrelay.sweep.scenarios import derive_seed
from skyrelay.sweep.study import StudyError, load_study

DEMO = Path(__file__).resolve().parents[2] / "missions" / "demo.toml"


def study_file(tmp_path: Path, body: str, name: str = "study.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[study]\nname = "s"\nmission = "{DEMO}"\n{body}', encoding="utf-8")
    return path


def test_seeds_derive_from_the_study_seed_and_the_values_unless_named(tmp_path: Path) -> None:
    body = "replicates = 3\n[axes]\nuav.comm_range = [250.0, 300.0]\n"
    _, runs = expand(load_study(study_file(tmp_path, "seed = 1\n" + body)))
    _, again = expand(load_study(study_file(tmp_path, "seed = 1\n" + body, "b.toml")))
    _, other = expand(load_study(study_file(tmp_path, "seed = 2\n" + body, "c.toml")))
    assert len(runs) == 6
    assert [r.seed for r in runs] == [r.seed for r in again]  # reproducible
    assert [r.run_id for r in runs] == [r.run_id for r in again]
    assert len({r.seed for r in runs}) == 6  # every run its own seed
    assert len({r.run_id for r in runs}) == 6
    assert not {r.seed for r in runs} & {r.seed for r in other}
    assert [r.params[REPLICATE] for r in runs] == [0, 1, 2, 0, 1, 2]
    assert runs[0].seed == derive_seed("run", 1, runs[0].params)
    assert all(0 <= r.seed < 2**63 for r in runs)

    _, named = expand(load_study(study_file(tmp_path, "[axes]\nmission.seed = [4, 9]\n", "d.toml")))
    assert [r.seed for r in named] == [4, 9]


def test_each_run_flies_its_values(tmp_path: Path) -> None:
    study = load_study(
        study_file(
            tmp_path,
            """
[axes]
uav.comm_range = [250.0, 320.0]
behavior.controller = ["safe", "paper"]
""",
        )
    )
    template, runs = expand(study)
    terrain = load_mission(DEMO).terrain
    missions = [build_run_mission(template, r, terrain) for r in runs]
    assert [(m.uav.comm_range, m.behavior.controller) for m in missions] == [
        (250.0, "safe"),
        (250.0, "paper"),
        (320.0, "safe"),
        (320.0, "paper"),
    ]
    assert [m.seed for m in missions] == [r.seed for r in runs]
    assert study.mission_data["uav"]["comm_range"] == 300.0  # the template is untouched


def test_a_value_no_mission_accepts_stops_the_study_before_it_runs(tmp_path: Path) -> None:
    path = study_file(tmp_path, "[axes]\nuav.comm_range = [300.0, 40.0]\n")
    with pytest.raises(StudyError) as err:
        expand(load_study(path))
    text = str(err.value)
    assert text.startswith(f"{path}: axes (run 1: uav.comm_range=40.0): uav.sense_range: ")
    assert "\n" not in text
    unknown = study_file(tmp_path, "[axes]\nuav.colour = [1, 2]\n", "u.toml")
    with pytest.raises(StudyError, match=r"uav\.colour: unknown key"):
        expand(load_study(unknown))
    outside = study_file(tmp_path, "[axes]\nbase.position = [1]\n", "o.toml")
    with pytest.raises(StudyError, match=r"base\.position"):
        expand(load_study(outside))


def test_generated_scenarios_keep_base_and_target_clear_and_are_stable(tmp_path: Path) -> None:
    body = """seed = 11
[scenarios.endpoints]
pairs = 3
distance = 1000.0
area = [15800.0, 18000.0, 2800.0, 4800.0]
[scenarios.obstacles]
fields = {fields}
count = 8
radius = [20.0, 40.0]
area = [15800.0, 18000.0, 2800.0, 4800.0]
"""
    template, runs = expand(load_study(study_file(tmp_path, body.replace("{fields}", "2"))))
    _, more = expand(load_study(study_file(tmp_path, body.replace("{fields}", "4"), "m.toml")))
    terrain = load_mission(DEMO).terrain
    assert len(runs) == 6
    for run in runs:
        mission = build_run_mission(template, run, terrain)
        base, target = np.array(mission.base_agl[:2]), np.array(mission.target_agl[:2])
        assert math.isclose(float(np.linalg.norm(target - base)), 1000.0, rel_tol=1e-9)
        obstacles = mission.obstacles
        assert len(obstacles) == 8
        margin = mission.uav.size + mission.uav.safe_distance
        for point in (base, target):
            gaps = np.linalg.norm(obstacles.centers_m - point, axis=1) - obstacles.radii_m
            assert gaps.min() > margin
        c = obstacles.centers_m
        apart = np.linalg.norm(c[:, None] - c[None], axis=2)
        np.fill_diagonal(apart, np.inf)
        assert (apart > obstacles.radii_m[:, None] + obstacles.radii_m[None]).all()
        assert ((c[:, 0] >= 15800) & (c[:, 0] <= 18000)).all()
    # field k and pair j are the same scenario however many fields the study draws
    first = {r.params["scenario.obstacle_field"]: r.overrides["obstacles"] for r in runs}
    wider = {r.params["scenario.obstacle_field"]: r.overrides["obstacles"] for r in more}
    assert first[0] == wider[0]
    assert first[1] == wider[1]
    assert first[0] != first[1]


def test_scenarios_that_cannot_fit_are_study_errors(tmp_path: Path) -> None:
    far = study_file(tmp_path, "[scenarios.endpoints]\npairs = 1\ndistance = 1e9\n")
    with pytest.raises(StudyError, match=r"scenarios\.endpoints\.distance: .*does not fit"):
        expand(load_study(far))
    crowded = study_file(
        tmp_path,
        """[scenarios.obstacles]
fields = 1
count = 400
radius = [90.0, 99.0]
area = [16000.0, 17000.0, 3000.0, 4000.0]
""",
        "c.toml",
    )
    with pytest.raises(StudyError, match=r"scenarios\.obstacles\.count: placed only"):
        expand(load_study(crowded))
    off_dem = study_file(
        tmp_path,
        """[scenarios.obstacles]
fields = 1
count = 1
radius = [9.0, 9.0]
area = [-5000.0, 17000.0, 3000.0, 4000.0]
""",
        "d.toml",
    )
    with pytest.raises(StudyError, match=r"scenarios\.obstacles\.area: .*not inside the DEM"):
        expand(load_study(off_dem))
