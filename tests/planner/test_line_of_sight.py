"""A ridge between base and target: the paper's planner puts a hidden link across it; with
the line-of-sight term (``pso.line_of_sight``) every link of the chain is in sight.

The DEM is a real GeoTIFF written here: flat ground at 200 m with a ridge 150 m high
across the way, 1.3 km between base and target, UAVs flying 40..100 m above ground.
The link model (``[radio] line_of_sight = true``) judges the planned chains.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.transform import from_origin

from planner.link_model import LinkModel
from planner.mission import Mission, load_mission
from planner.offline import simulate
from planner.sight import line_of_sight

SPACING_M = 10.0
RIDGE_X_M = 600.0  # crest
RIDGE_HALF_WIDTH_M = 60.0
RIDGE_HEIGHT_M = 150.0
GROUND_M = 200.0

MISSION = """
[mission]
name = "ridge"
seed = {seed}
description = "A ridge 150 m high between base and target"

[terrain]
dem = "ridge.tif"
frame = "pixel"
grid_spacing_m = 10.0

[base]
position = [100.0, 300.0, 10.0]

[target]
position = [1400.0, 300.0, 50.0]

[uav]
count = 8
altitude = [40.0, 100.0]

[pso]
line_of_sight = {los}

[radio]
line_of_sight = true
"""


def ridge_heights() -> np.ndarray:
    rows, cols = 61, 151  # y 0..600 m, x 0..1500 m
    x = np.arange(cols) * SPACING_M
    profile = np.clip(1.0 - np.abs(x - RIDGE_X_M) / RIDGE_HALF_WIDTH_M, 0.0, 1.0)
    return np.tile(GROUND_M + RIDGE_HEIGHT_M * profile, (rows, 1)).astype(np.float32)


@pytest.fixture(scope="module")
def ridge_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("ridge")
    heights = ridge_heights()
    rows, cols = heights.shape
    with rasterio.open(
        folder / "ridge.tif",
        "w",
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float32",
        transform=from_origin(0, rows, 1, 1),  # a pixel grid; keeps rasterio from warning
    ) as dem:
        dem.write(heights, 1)
    return folder


def ridge_mission(folder: Path, *, los: bool, seed: int) -> Mission:
    path = folder / f"ridge_{los}_{seed}.toml"
    path.write_text(MISSION.format(los=str(los).lower(), seed=seed))
    return load_mission(path)


def planned_chain(mission: Mission) -> np.ndarray:
    result = simulate(mission)
    assert result.reached_target, result.state.reason
    return np.vstack([mission.base_m, *result.state.nodes_m])


def test_the_ridge_is_where_it_should_be(ridge_dir: Path) -> None:
    mission = ridge_mission(ridge_dir, los=False, seed=1)
    t = mission.terrain
    assert t.height_at_point(RIDGE_X_M, 300.0) == pytest.approx(GROUND_M + RIDGE_HEIGHT_M)
    assert t.height_at_point(100.0, 300.0) == pytest.approx(GROUND_M)
    # base and target cannot see each other, whatever the altitude band allows
    high = mission.uav.altitude[1]
    base = mission.base_m + np.array([0.0, 0.0, high])
    target = mission.target_m + np.array([0.0, 0.0, high])
    assert not line_of_sight(t, mission.obstacles, [base], [target], step_m=5.0)[0]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_without_the_sight_term_a_link_is_hidden_with_it_none(ridge_dir: Path, seed: int) -> None:
    blind = ridge_mission(ridge_dir, los=False, seed=seed)
    sighted = ridge_mission(ridge_dir, los=True, seed=seed)
    model = LinkModel.from_mission(blind)  # the radio needs sight in both missions
    assert model.radio.line_of_sight

    chain = planned_chain(blind)
    links = model.links(chain[:-1], chain[1:])
    assert links.in_range.all()  # the paper's constraint holds ...
    hidden = np.flatnonzero(~links.line_of_sight)
    assert hidden.size >= 1  # ... yet some link runs through the ridge
    a, b = chain[hidden[0]], chain[hidden[0] + 1]
    assert a[0] < RIDGE_X_M < b[0]  # it is the link that crosses the crest

    chain = planned_chain(sighted)
    links = model.links(chain[:-1], chain[1:])
    assert links.usable.all(), links.line_of_sight
    # the chain climbs: some node is on the ridge, above the ground either side
    assert any(abs(x - RIDGE_X_M) < RIDGE_HALF_WIDTH_M for x in chain[:, 0])
