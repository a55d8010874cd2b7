"""Terrain: a regular height grid over the mission frame, with vectorised lookups.

Row ``i`` of ``heights_m`` lies at ``y = y0_m + i * dy_m`` and column ``j`` at
``x = x0_m + j * dx_m`` (cell centres). For the paper's DEM in the reference "pixel"
frame that is simply x = column, y = row, one unit per metre, and heights looked up at
(row, column), as the authors' MATLAB code does. Heights are metres AMSL; the loader has
already replaced nodata and set negative heights to 0 (the paper's rule).

Lookups outside the grid clamp to its edge: a UAV just outside the DEM sees the edge
height rather than an exception, while ``contains`` says where the DEM really is.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planner.geo import GeoOrigin

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class Terrain:
    """A DEM resampled (if need be) onto the mission frame's regular grid."""

    heights_m: FloatArray
    dx_m: float = 1.0
    dy_m: float = 1.0
    x0_m: float = 0.0
    y0_m: float = 0.0
    name: str = "grid"
    # Geodetic anchor of the mission frame when the DEM says where it is (GeoTIFF CRS or
    # the built-in DEM); a mission's [terrain] origin overrides it.
    origin: GeoOrigin | None = None
    crs: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        h = np.ascontiguousarray(self.heights_m, dtype=np.float64)
        if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"heights_m must be a 2-D grid of at least 2x2, got shape {h.shape}")
        if not np.all(np.isfinite(h)):
            raise ValueError("heights_m must be finite everywhere (fill nodata before)")
        for name in ("dx_m", "dy_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        h.setflags(write=False)
        object.__setattr__(self, "heights_m", h)

    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.heights_m.shape
        return rows, cols

    @property
    def x_max_m(self) -> float:
        return self.x0_m + (self.shape[1] - 1) * self.dx_m

    @property
    def y_max_m(self) -> float:
        return self.y0_m + (self.shape[0] - 1) * self.dy_m

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the grid's cell centres, in metres."""
        return self.x0_m, self.x_max_m, self.y0_m, self.y_max_m

    def contains(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        x_min, x_max, y_min, y_max = self.bounds
        inside: npt.NDArray[np.bool_] = (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)
        return inside

    def height_at(self, x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> FloatArray:
        """Bilinear terrain height (m AMSL) at any array of points; clamps at the edges."""
        x = np.asarray(x_m, dtype=np.float64)
        y = np.asarray(y_m, dtype=np.float64)
        rows, cols = self.shape
        u = np.clip((x - self.x0_m) / self.dx_m, 0.0, cols - 1.0)
        v = np.clip((y - self.y0_m) / self.dy_m, 0.0, rows - 1.0)
        j0 = np.minimum(u.astype(np.intp), cols - 2)
        i0 = np.minimum(v.astype(np.intp), rows - 2)
        fu = u - j0
        fv = v - i0
        h = self.heights_m
        top = h[i0, j0] * (1.0 - fu) + h[i0, j0 + 1] * fu
        bottom = h[i0 + 1, j0] * (1.0 - fu) + h[i0 + 1, j0 + 1] * fu
        result: FloatArray = top * (1.0 - fv) + bottom * fv
        return result

    def height_at_point(self, x_m: float, y_m: float) -> float:
        return float(self.height_at(x_m, y_m))
