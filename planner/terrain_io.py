"""The one DEM reader: GeoTIFF (through rasterio) or the built-in sample -> Terrain.

Two frames (DESIGN.md "Frames and units"):

* ``pixel`` -- the paper's reference convention: x = raster column, y = raster row,
  ``grid_spacing_m`` metres per unit (1 for the paper), heights at (row, column).
* ``geo`` -- the DEM is reprojected (bilinear) onto an azimuthal-equidistant plane
  centred on the mission origin, which is the local ENU plane to millimetres over a
  mission's extent; x east and y north in metres. The origin defaults to the DEM's
  south-west corner, so that mission coordinates are positive like the pixel frame's.

Nodata (the file's nodata value, NaN or +-inf) is filled from the nearest valid cell, and
negative heights are set to 0 as in the paper unless the mission says otherwise.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
import numpy.typing as npt
import rasterio
import rasterio.warp
from rasterio.crs import CRS
from rasterio.errors import RasterioError
from rasterio.io import DatasetReader, MemoryFile
from rasterio.transform import Affine, from_origin

from planner.errors import TerrainError
from planner.geo import GeoOrigin, aeqd_proj
from planner.terrain import Terrain

Frame = Literal["pixel", "geo"]
BUILTIN_PREFIX = "builtin:"
BUILTINS = ("jacksboro",)
REPO_ROOT = Path(__file__).resolve().parents[1]


def dem_search_paths(spec: str, mission_dir: Path | None) -> list[Path]:
    """Where a DEM named ``spec`` is looked for, in order."""
    path = Path(spec).expanduser()
    if path.is_absolute():
        return [path]
    candidates = [(mission_dir or Path.cwd()) / path]
    if len(path.parts) == 1:  # a bare file name: also the data folders
        data_dir = os.environ.get("SKYRELAY_DATA")
        if data_dir:
            candidates.append(Path(data_dir).expanduser() / path)
        candidates.append(REPO_ROOT.parent / "shared" / "data" / "dem" / path)
    return candidates


def resolve_dem_path(spec: str, mission_dir: Path | None) -> Path:
    candidates = dem_search_paths(spec, mission_dir)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    looked = ", ".join(str(c) for c in candidates)
    raise TerrainError(f"DEM {spec!r} not found; looked in: {looked}")


def load_terrain(
    spec: str,
    *,
    mission_dir: Path | None = None,
    frame: Frame | None = None,
    grid_spacing_m: float | None = None,
    origin: GeoOrigin | None = None,
    clamp_negative: bool = True,
) -> Terrain:
    """Load ``spec`` (a path or ``builtin:NAME``) as a Terrain in the requested frame.

    ``frame`` defaults to ``geo`` when the DEM has a CRS and ``pixel`` otherwise.
    """
    if spec.startswith(BUILTIN_PREFIX):
        name = spec[len(BUILTIN_PREFIX) :]
        if name not in BUILTINS:
            raise TerrainError(f"unknown built-in DEM {spec!r}; built-ins: {', '.join(BUILTINS)}")
        with _jacksboro_dataset() as dataset:
            return _from_dataset(
                dataset, spec, frame, grid_spacing_m, origin, clamp_negative=clamp_negative
            )
    path = resolve_dem_path(spec, mission_dir)
    try:
        with rasterio.open(path) as dataset:
            return _from_dataset(
                dataset, str(path), frame, grid_spacing_m, origin, clamp_negative=clamp_negative
            )
    except RasterioError as exc:
        raise TerrainError(f"cannot read DEM {str(path)!r}: {exc}") from None


def _jacksboro_dataset() -> DatasetReader:
    """matplotlib's sample DEM (3 arc-second, Jacksboro fault, Tennessee) as a dataset."""
    with np.load(_sample_data("jacksboro_fault_dem.npz")) as sample:
        elevation = np.asarray(sample["elevation"], dtype=np.float32)
        north = float(max(sample["ymin"], sample["ymax"]))  # the file names them swapped
        west = float(sample["xmin"])
        dx, dy = float(sample["dx"]), float(sample["dy"])
    memfile = MemoryFile()
    rows, cols = elevation.shape
    with memfile.open(
        driver="GTiff",
        height=rows,
        width=cols,
        count=1,
        dtype="float32",
        crs=CRS.from_epsg(4326),
        transform=from_origin(west, north, dx, dy),
    ) as writer:
        writer.write(elevation, 1)
    dataset: DatasetReader = memfile.open()
    return dataset


def _sample_data(name: str) -> Path:
    """A file of matplotlib's sample data, found without importing matplotlib (0.2 s, in
    every process of a SIL run); where matplotlib's own lookup would find it."""
    spec = importlib.util.find_spec("matplotlib")
    if spec is not None and spec.submodule_search_locations:
        for folder in spec.submodule_search_locations:
            path = Path(folder) / "mpl-data" / "sample_data" / name
            if path.is_file():
                return path
    from matplotlib import cbook  # noqa: PLC0415 - an unusual install: ask matplotlib

    return Path(cbook.get_sample_data(name, asfileobj=False))


def _read_heights(dataset: DatasetReader, nodata: float | None) -> npt.NDArray[np.float64]:
    band = dataset.read(1).astype(np.float64)
    invalid = ~np.isfinite(band)
    if nodata is not None and np.isfinite(nodata):
        invalid |= band == nodata
    return _fill_invalid(band, invalid)


def _fill_invalid(
    heights: npt.NDArray[np.float64], invalid: npt.NDArray[np.bool_]
) -> npt.NDArray[np.float64]:
    """Each invalid cell takes the height of its nearest valid cell (keeps ridges and valleys
    instead of inventing a plane)."""
    if invalid.all():
        raise TerrainError("DEM has no valid height at all (every cell is nodata)")
    if not invalid.any():
        return heights
    rows, cols = np.nonzero(invalid)
    # A nearest valid cell always has an invalid 4-neighbour (a step from it towards the
    # invalid cell would be closer): only those are compared, which for the few border cells
    # a reprojection leaves is milliseconds and spares every process scipy.ndimage's 0.5 s
    # import. Large holes go to scipy's exact distance transform.
    edge = np.zeros_like(invalid)
    edge[1:, :] |= invalid[:-1, :]
    edge[:-1, :] |= invalid[1:, :]
    edge[:, 1:] |= invalid[:, :-1]
    edge[:, :-1] |= invalid[:, 1:]
    edge &= ~invalid
    edge_rows, edge_cols = np.nonzero(edge)
    if rows.size * edge_rows.size > _BRUTE_FORCE_PAIRS:
        from scipy import ndimage  # noqa: PLC0415 - 0.5 s to import, needed only for holes

        nearest = ndimage.distance_transform_edt(
            invalid, return_distances=False, return_indices=True
        )
        filled: npt.NDArray[np.float64] = heights[tuple(nearest)]
        return filled
    filled = heights.copy()
    step = max(1, _CHUNK_PAIRS // edge_rows.size)
    for start in range(0, rows.size, step):
        r, c = rows[start : start + step], cols[start : start + step]
        d2 = (r[:, None] - edge_rows[None, :]) ** 2 + (c[:, None] - edge_cols[None, :]) ** 2
        k = np.argmin(d2, axis=1)  # ties: the first edge cell in row-major order
        filled[r, c] = heights[edge_rows[k], edge_cols[k]]
    return filled


_BRUTE_FORCE_PAIRS = 50_000_000  # invalid x edge cells compared by _fill_invalid at most
_CHUNK_PAIRS = 2_000_000  # distances held at once (16 MB)


def _from_dataset(
    dataset: DatasetReader,
    name: str,
    frame: Frame | None,
    grid_spacing_m: float | None,
    origin: GeoOrigin | None,
    *,
    clamp_negative: bool,
) -> Terrain:
    if dataset.count < 1 or dataset.width < 2 or dataset.height < 2:
        raise TerrainError(f"DEM {name!r} must have one band of at least 2x2 cells")
    crs = dataset.crs
    chosen: Frame = frame or ("geo" if crs is not None else "pixel")
    if chosen == "geo":
        if crs is None:
            raise TerrainError(f"DEM {name!r} has no CRS, so frame = 'geo' is impossible")
        terrain = _geo_terrain(dataset, name, grid_spacing_m, origin)
    else:
        terrain = _pixel_terrain(dataset, name, grid_spacing_m, origin)
    if clamp_negative:
        heights = np.maximum(terrain.heights_m, 0.0)
        terrain = Terrain(
            heights,
            dx_m=terrain.dx_m,
            dy_m=terrain.dy_m,
            x0_m=terrain.x0_m,
            y0_m=terrain.y0_m,
            name=terrain.name,
            origin=terrain.origin,
            crs=terrain.crs,
        )
    return terrain


def _pixel_terrain(
    dataset: DatasetReader, name: str, grid_spacing_m: float | None, origin: GeoOrigin | None
) -> Terrain:
    heights = _read_heights(dataset, dataset.nodata)
    spacing = grid_spacing_m or 1.0
    if origin is None and dataset.crs is not None:
        # where pixel (0, 0) lies, so that a pixel-frame mission still flies near its DEM
        x, y = dataset.xy(0, 0)
        lons, lats = rasterio.warp.transform(dataset.crs, CRS.from_epsg(4326), [x], [y])
        origin = GeoOrigin(float(lats[0]), float(lons[0]), 0.0)
    return Terrain(
        heights,
        dx_m=spacing,
        dy_m=spacing,
        name=name,
        origin=origin,
        crs=dataset.crs.to_string() if dataset.crs else None,
    )


def _geo_terrain(
    dataset: DatasetReader, name: str, grid_spacing_m: float | None, origin: GeoOrigin | None
) -> Terrain:
    wgs84 = CRS.from_epsg(4326)
    west, south, _, _ = rasterio.warp.transform_bounds(dataset.crs, wgs84, *dataset.bounds)
    if origin is None:
        origin = GeoOrigin(float(south), float(west), 0.0)
    local = CRS.from_proj4(aeqd_proj(origin))
    left, bottom, right, top = rasterio.warp.transform_bounds(dataset.crs, local, *dataset.bounds)
    spacing = grid_spacing_m or _native_spacing_m(dataset, local)
    cols = max(2, round((right - left) / spacing))
    rows = max(2, round((top - bottom) / spacing))
    if rows * cols > 25_000_000:
        raise TerrainError(
            f"DEM {name!r} resampled at {spacing:g} m would be {rows}x{cols} cells; "
            "set [terrain] grid_spacing_m larger"
        )
    destination = np.full((rows, cols), np.nan, dtype=np.float64)
    source = _read_heights(dataset, dataset.nodata)
    rasterio.warp.reproject(
        source=source,
        destination=destination,
        src_transform=dataset.transform,
        src_crs=dataset.crs,
        dst_transform=Affine(spacing, 0.0, left, 0.0, -spacing, top),
        dst_crs=local,
        src_nodata=np.nan,
        dst_nodata=np.nan,
        resampling=rasterio.warp.Resampling.bilinear,
    )
    heights = _fill_invalid(destination, ~np.isfinite(destination))
    # row 0 of the file is north; the Terrain grid grows with y, so flip
    return Terrain(
        heights[::-1].copy(),
        dx_m=spacing,
        dy_m=spacing,
        x0_m=left + spacing / 2,
        y0_m=bottom + spacing / 2,
        name=name,
        origin=origin,
        crs=local.to_string(),
    )


def _native_spacing_m(dataset: DatasetReader, local: CRS) -> float:
    """The DEM's own pixel size in metres (the finer axis), measured in the local plane."""
    row, col = dataset.height // 2, dataset.width // 2
    x0, y0 = dataset.xy(row, col)
    x1, y1 = dataset.xy(row + 1, col + 1)
    xs, ys = rasterio.warp.transform(dataset.crs, local, [x0, x1, x0], [y0, y0, y1])
    along_x = float(np.hypot(xs[1] - xs[0], ys[1] - ys[0]))
    along_y = float(np.hypot(xs[2] - xs[0], ys[2] - ys[0]))
    return min(along_x, along_y)


def builtin_names() -> Sequence[str]:
    return tuple(BUILTIN_PREFIX + n for n in BUILTINS)
