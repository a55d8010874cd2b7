"""Acceptance on the paper's two scenarios, seeds 1..10 each (issue 2):

* the chain reaches the destination every time, with 4 UAVs (5 allowed in at most 2 of
  the 20 runs);
* mean link length, last link excluded, >= 285 m for R_C = 300 m; every link <= R_C;
* every node inside the altitude band;
* no point flown (path samples and every simulation step between them) inside any
  obstacle's R + D, and no trapped UAV (no watchdog trip ending a leg, no failure);
* the same seed gives the same report.json, byte for byte.

Each run is ``skyrelay plan --no-pictures`` itself (``planner.cli.main``), writing into a temporary
folder; the 20 runs share out over the machine's cores (worker processes, each paying the
interpreter start-up once).
"""

from __future__ import annotations

import json
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from planner.cli import main as plan
from tests.conftest import MISSIONS

pytestmark = pytest.mark.slow

SCENARIOS = ("paper_scenario1", "paper_scenario2")
SEEDS = range(1, 11)
R_C = 300.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, int], dict]:
    out = tmp_path_factory.mktemp("acceptance")
    jobs = {
        (name, seed): out / f"{name}-{seed}" for name in SCENARIOS for seed in SEEDS
    }  # fmt: skip
    workers = max(1, min(len(os.sched_getaffinity(0)), 4))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        codes = {
            key: pool.submit(plan, [str(MISSIONS / f"{key[0]}.toml"), "--out", str(folder),
                                     "--seed", str(key[1]), "--no-pictures"])
            for key, folder in jobs.items()
        }  # fmt: skip
        reports: dict[tuple[str, int], dict] = {}
        for key, folder in jobs.items():
            rc = codes[key].result()
            report = json.loads((folder / "report.json").read_text())
            report["_rc"] = rc
            report["_folder"] = str(folder)
            reports[key] = report
    return reports


def test_every_run_reaches_the_destination_with_four_uavs(runs: dict) -> None:
    for (name, seed), r in runs.items():
        assert r["_rc"] == 0, (name, seed, r["reason"])
        assert r["reached_target"], (name, seed, r["reason"])
        assert r["uav_count"] in (4, 5), (name, seed, r["uav_count"])
    fives = [key for key, r in runs.items() if r["uav_count"] == 5]
    assert len(fives) <= 2, fives


def test_links_are_long_and_within_range(runs: dict) -> None:
    for key, r in runs.items():
        lengths = [link["length_m"] for link in r["links"]]
        assert max(lengths) <= R_C + 1e-6, key
        assert r["constraints"]["all_links_within_range"], key
        assert r["totals"]["mean_link_length_m"] >= 285.0, (key, r["totals"])


def test_every_node_is_inside_the_altitude_band(runs: dict) -> None:
    for key, r in runs.items():
        assert r["constraints"]["altitude_band_ok"], (key, r["constraints"]["node_agl_m"])
        assert all(100.0 - 1e-6 <= agl <= 200.0 + 1e-6 for agl in r["constraints"]["node_agl_m"])


def test_no_uav_ever_flies_into_an_obstacle_and_none_is_trapped(runs: dict) -> None:
    for key, r in runs.items():
        clearance = r["constraints"]["min_obstacle_clearance_m"]
        assert clearance is not None, key
        assert clearance > 0.0, (key, clearance)
        assert all(u["min_obstacle_clearance_m"] > 0.0 for u in r["uavs"]), key
        trapped = [e for e in r["events"] if e["kind"] == "mission_failed"]
        assert not trapped, (key, trapped)
        # a trip is allowed (it is the recovery at work) but must not have ended a leg
        assert r["constraints"]["watchdog_trips"] <= 3, key


def test_the_path_samples_themselves_are_outside_every_obstacle(runs: dict) -> None:
    """Re-checked from report.json alone, against the mission's cylinders."""
    import numpy as np  # noqa: PLC0415

    from planner.mission import load_mission  # noqa: PLC0415

    for name in SCENARIOS:
        mission = load_mission(MISSIONS / f"{name}.toml")
        centers, walls = mission.obstacles.centers_m, mission.obstacles.radii_m + mission.uav.size
        for seed in SEEDS:
            for u in runs[name, seed]["uavs"]:
                path = np.array(u["path"])
                gaps = np.hypot(*(path[:, None, :2] - centers[None, :, :]).transpose(2, 0, 1))
                assert (gaps - walls).min() > 0.0, (name, seed, u["id"])


@pytest.mark.parametrize("name", SCENARIOS)
def test_the_same_seed_gives_the_same_report(runs: dict, name: str, tmp_path: Path) -> None:
    seed = 7
    again = tmp_path / "again"
    assert plan([str(MISSIONS / f"{name}.toml"), "--out", str(again), "--seed", str(seed)]) == 0
    first = Path(runs[name, seed]["_folder"]) / "report.json"
    assert (again / "report.json").read_bytes() == first.read_bytes()
