"""Terrain grid lookups and the DEM loader, on synthetic grids and the real DEMs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from hypothesis import given
from hypothesis import strategies as st
from rasterio.crs import CRS
from rasterio.transform import from_origin

from planner import GeoOrigin, Terrain, TerrainError, load_terrain, terrain_io
from planner.terrain_io import dem_search_paths


def test_bilinear_matches_the_formula_inside_a_cell() -> None:
    t = Terrain(np.array([[0.0, 10.0], [20.0, 40.0]]), dx_m=2.0, dy_m=4.0, x0_m=100.0, y0_m=50.0)
    # (x, y) = (101, 53): u = 0.5, v = 0.75
    expected = (0 * 0.5 + 10 * 0.5) * 0.25 + (20 * 0.5 + 40 * 0.5) * 0.75
    assert t.height_at(101.0, 53.0) == pytest.approx(expected)
    assert t.height_at_point(100.0, 50.0) == 0.0
    assert t.height_at_point(102.0, 54.0) == 40.0


def test_lookup_clamps_outside_the_grid_and_contains_says_so() -> None:
    t = Terrain(np.array([[1.0, 2.0], [3.0, 4.0]]))
    assert t.height_at(-5.0, -5.0) == 1.0
    assert t.height_at(9.0, 9.0) == 4.0
    assert list(t.contains([0.5, -0.1, 1.0], [0.5, 0.5, 1.01])) == [True, False, False]


@given(
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=50),
    st.lists(st.floats(-1e3, 1e3), min_size=1, max_size=50),
)
def test_heights_stay_within_the_grid_range(xs: list[float], ys: list[float]) -> None:
    rng = np.random.default_rng(0)
    t = Terrain(rng.uniform(10, 90, (7, 9)), dx_m=3.0, dy_m=5.0, x0_m=-4.0)
    n = min(len(xs), len(ys))
    h = t.height_at(np.array(xs[:n]), np.array(ys[:n]))
    assert h.shape == (n,)
    assert np.all(h >= t.heights_m.min() - 1e-9)
    assert np.all(h <= t.heights_m.max() + 1e-9)


def test_pixel_lookup_at_integer_points_is_the_raster_value(shared_data: Path) -> None:
    # the reference convention: x = column, y = row, heights at (row, column)
    t = load_terrain("ChrismasTerrain.tif", frame="pixel")
    with rasterio.open(shared_data / "dem" / "ChrismasTerrain.tif") as ds:
        raw = ds.read(1).astype(np.float64)
    assert t.shape == raw.shape == (879, 1045)
    rows = np.array([0, 100, 820, 878])
    cols = np.array([0, 200, 880, 1044])
    assert np.allclose(t.height_at(cols, rows), np.maximum(raw[rows, cols], 0.0))
    assert t.origin is not None
    assert -10.6 < t.origin.lat_deg < -10.4  # Christmas Island
    assert 105.5 < t.origin.lon_deg < 105.7


def test_geo_frame_has_the_dem_pixel_size_and_north_up(shared_data: Path) -> None:
    t = load_terrain("ChrismasTerrain.tif", frame="geo")
    assert t.dx_m == pytest.approx(5.0, rel=0.01)
    with rasterio.open(shared_data / "dem" / "ChrismasTerrain.tif") as ds:
        raw = ds.read(1)
    # the file's first row is north: in the mission frame it must be the largest y
    assert np.allclose(t.heights_m[-1, 1:-1].mean(), raw[0].mean(), rtol=0.02)
    assert t.heights_m.min() >= 0


def test_nodata_and_negative_heights(tmp_path: Path) -> None:
    data = np.array([[5.0, -3.0, 7.0], [-9999.0, 8.0, 9.0], [1.0, 2.0, np.nan]], dtype=np.float32)
    path = tmp_path / "holes.tif"
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        height=3,
        width=3,
        count=1,
        dtype="float32",
        crs=CRS.from_epsg(32611),
        transform=from_origin(500000, 3800000, 10, 10),
        nodata=-9999.0,
    ) as ds:
        ds.write(data, 1)
    t = load_terrain(str(path), frame="pixel")
    h = t.heights_m
    assert np.all(np.isfinite(h))
    assert h[0, 1] == 0.0  # negative -> 0 (the paper)
    assert h[1, 0] in {5.0, 8.0, 1.0}  # nodata filled from a neighbour, not -9999
    kept = load_terrain(str(path), frame="pixel", clamp_negative=False)
    assert kept.heights_m[0, 1] == -3.0


@pytest.mark.parametrize("brute_force_pairs", [10**12, 0], ids=["edge-cells", "scipy"])
def test_a_hole_takes_the_height_of_its_nearest_valid_cell(
    brute_force_pairs: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    from scipy import ndimage  # noqa: PLC0415 - the oracle: its exact distance transform

    monkeypatch.setattr(terrain_io, "_BRUTE_FORCE_PAIRS", brute_force_pairs)
    monkeypatch.setattr(terrain_io, "_CHUNK_PAIRS", 50)  # many chunks, even on small grids
    rng = np.random.default_rng(3)
    for _ in range(150):
        shape = (int(rng.integers(2, 30)), int(rng.integers(2, 30)))
        invalid = rng.random(shape) < rng.random()
        if invalid.all():
            continue
        heights = rng.random(shape) * 100.0
        filled = terrain_io._fill_invalid(heights, invalid)
        assert np.array_equal(filled[~invalid], heights[~invalid])
        distance = ndimage.distance_transform_edt(invalid)
        for r, c in zip(*np.nonzero(invalid), strict=True):
            # the value of a valid cell at the nearest distance (ties: either)
            at = np.argwhere(~invalid & (heights == filled[r, c]))
            assert np.hypot(at[:, 0] - r, at[:, 1] - c).min() == pytest.approx(distance[r, c])


def test_all_nodata_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.tif"
    with rasterio.open(
        path, "w", driver="GTiff", height=2, width=2, count=1, dtype="float32", nodata=-1.0
    ) as ds:
        ds.write(np.full((2, 2), -1.0, dtype=np.float32), 1)
    with pytest.raises(TerrainError, match="no valid height"):
        load_terrain(str(path))


def test_builtin_jacksboro() -> None:
    t = load_terrain("builtin:jacksboro")
    assert t.origin == GeoOrigin(36.44625, -84.41375, 0.0)
    assert 230 < t.heights_m.min() < 260
    assert 1000 < t.heights_m.max() < 1080
    assert 70 < t.dx_m < 80  # 3 arc-seconds of longitude at 36.6 N


def test_missing_dem_says_where_it_looked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SKYRELAY_DATA", str(tmp_path / "data"))
    with pytest.raises(TerrainError) as info:
        load_terrain("nowhere.tif", mission_dir=tmp_path)
    message = str(info.value)
    assert "nowhere.tif" in message
    assert str(tmp_path / "data" / "nowhere.tif") in message
    assert "shared/data/dem/nowhere.tif" in message
    assert "\n" not in message


def test_skyrelay_data_is_searched(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = tmp_path / "data"
    data.mkdir()
    with rasterio.open(
        data / "flat.tif", "w", driver="GTiff", height=4, width=4, count=1, dtype="float32"
    ) as ds:
        ds.write(np.full((4, 4), 12.0, dtype=np.float32), 1)
    monkeypatch.setenv("SKYRELAY_DATA", str(data))
    assert dem_search_paths("flat.tif", tmp_path / "m")[1] == data / "flat.tif"
    assert load_terrain("flat.tif", mission_dir=tmp_path / "m").height_at_point(1, 1) == 12.0


def test_unreadable_dem(tmp_path: Path) -> None:
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"II*\x00 this is not a tiff")
    with pytest.raises(TerrainError, match="cannot read DEM"):
        load_terrain(str(bad))
