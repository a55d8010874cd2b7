"""Vertical cylinder obstacles (the paper's threats), as arrays for vectorised queries."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class Obstacles:
    """``n`` cylinders: centres (n, 2) in the mission frame, radii (n,), tops AGL (n,).

    A top of ``inf`` means the cylinder is as tall as the sky, which is how the paper
    treats every obstacle (its planner is 2-D in obstacles).
    """

    centers_m: FloatArray
    radii_m: FloatArray
    heights_m: FloatArray

    def __post_init__(self) -> None:
        centers = np.asarray(self.centers_m, dtype=np.float64).reshape(-1, 2)
        radii = np.asarray(self.radii_m, dtype=np.float64).reshape(-1)
        heights = np.asarray(self.heights_m, dtype=np.float64).reshape(-1)
        if not (len(centers) == len(radii) == len(heights)):
            raise ValueError("centers_m, radii_m and heights_m must have the same length")
        if np.any(radii <= 0) or not np.all(np.isfinite(radii)):
            raise ValueError("radii_m must be positive and finite")
        for arr in (centers, radii, heights):
            arr.setflags(write=False)
        object.__setattr__(self, "centers_m", centers)
        object.__setattr__(self, "radii_m", radii)
        object.__setattr__(self, "heights_m", heights)

    @classmethod
    def none(cls) -> Obstacles:
        return cls(np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.radii_m)

    def center_distances(self, xy: npt.ArrayLike) -> FloatArray:
        """Horizontal distance from each point (m, 2) to each centre -> (m, n)."""
        points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        delta = points[:, None, :] - self.centers_m[None, :, :]
        distances: FloatArray = np.hypot(delta[..., 0], delta[..., 1])
        return distances

    def clearance(self, xy: npt.ArrayLike) -> FloatArray:
        """Horizontal distance from each point to the nearest cylinder wall (negative inside).

        ``inf`` when there are no obstacles.
        """
        points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        if len(self) == 0:
            return np.full(len(points), np.inf)
        gaps: FloatArray = (self.center_distances(points) - self.radii_m[None, :]).min(axis=1)
        return gaps

    def visible_from(self, xy: npt.ArrayLike, sense_range_m: float) -> Obstacles:
        """The obstacles a UAV at ``xy`` senses: centre within R_S + radius (reference rule)."""
        d = self.center_distances(xy)[0]
        keep = d <= sense_range_m + self.radii_m
        return Obstacles(self.centers_m[keep], self.radii_m[keep], self.heights_m[keep])
