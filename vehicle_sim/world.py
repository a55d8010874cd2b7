"""The world the vehicles fly in: ground height and collision checks (pure, no I/O).

Ground is the mission's DEM (bilinear, clamped at its edges like planner.Terrain) or a
flat plane at the home altitude. Collision checks run over the whole fleet at once on
the segment each vehicle flew since the last check, so a fast pass through a thin
obstacle or a crossing of two vehicles between checks is not missed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from planner import Obstacles, Terrain

FloatArray = npt.NDArray[np.float64]


class Ground(Protocol):
    def height_m(self, x_m: float, y_m: float) -> float:
        """Ground height (m AMSL, mission frame z) under a point."""
        ...


@dataclass(frozen=True, slots=True)
class FlatGround:
    z_m: float = 0.0

    def height_m(self, x_m: float, y_m: float) -> float:
        return self.z_m


class DemGround:
    """Scalar bilinear lookups on a Terrain grid, fast enough to call every step."""

    __slots__ = ("_cols", "_dx", "_dy", "_h", "_rows", "_x0", "_y0")

    def __init__(self, terrain: Terrain) -> None:
        self._h = terrain.heights_m
        self._rows, self._cols = terrain.shape
        self._dx, self._dy = terrain.dx_m, terrain.dy_m
        self._x0, self._y0 = terrain.x0_m, terrain.y0_m

    def height_m(self, x_m: float, y_m: float) -> float:
        u = min(max((x_m - self._x0) / self._dx, 0.0), self._cols - 1.0)
        v = min(max((y_m - self._y0) / self._dy, 0.0), self._rows - 1.0)
        if math.isnan(u) or math.isnan(v):  # NaN position: nothing sensible to look up
            return 0.0
        j = min(int(u), self._cols - 2)
        i = min(int(v), self._rows - 2)
        fu, fv = u - j, v - i
        h = self._h
        top = h.item(i, j) * (1.0 - fu) + h.item(i, j + 1) * fu
        bottom = h.item(i + 1, j) * (1.0 - fu) + h.item(i + 1, j + 1) * fu
        return top * (1.0 - fv) + bottom * fv


@dataclass(frozen=True, slots=True)
class Collision:
    kind: str  # "obstacle" | "vehicle"
    index: int  # vehicle index in the arrays passed in
    other: int  # obstacle index, or the other vehicle's index
    distance_m: float


def obstacle_hits(
    start: FloatArray,
    end: FloatArray,
    obstacles: Obstacles,
    ground_at_centres_m: FloatArray,
    *,
    size_m: float,
) -> list[Collision]:
    """Vehicles whose segment ``start -> end`` (n, 3) enters a cylinder (plus ``size_m/2``).

    ``ground_at_centres_m`` is the terrain height under each cylinder centre, so a finite
    cylinder's top is ``ground + height`` (heights are AGL, as in mission files).
    """
    if len(obstacles) == 0 or len(start) == 0:
        return []
    a = start[:, None, :2]
    b = end[:, None, :2]
    c = obstacles.centers_m[None, :, :]
    ab = b - a
    denom = np.einsum("ijk,ijk->ij", ab, ab)
    t = np.where(denom > 0, np.einsum("ijk,ijk->ij", c - a, ab) / np.maximum(denom, 1e-12), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = a + ab * t[..., None]
    dist = np.hypot(closest[..., 0] - c[..., 0], closest[..., 1] - c[..., 1])
    z = start[:, None, 2] + (end[:, None, 2] - start[:, None, 2]) * t
    top = ground_at_centres_m[None, :] + obstacles.heights_m[None, :]
    hit = (dist < obstacles.radii_m[None, :] + 0.5 * size_m) & (z < top)
    out = []
    for i, k in zip(*np.nonzero(hit), strict=True):
        out.append(Collision("obstacle", int(i), int(k), float(dist[i, k])))
    return out


def may_touch_obstacles(
    start: list[tuple[float, float, float]],
    end: list[tuple[float, float, float]],
    circles: list[tuple[float, float, float]],
) -> list[int]:
    """Indices of the segments ``start -> end`` that come within reach of a circle
    (x, y, radius plus half the vehicle size), judged from their start point and length:
    a superset of :func:`obstacle_hits`' vehicles, in plain floats (most steps have none,
    and numpy's per-call cost on a handful of vehicles is what a step would pay)."""
    near = []
    for i, ((sx, sy, _), (ex, ey, _)) in enumerate(zip(start, end, strict=True)):
        travel = math.hypot(ex - sx, ey - sy)
        for cx, cy, reach in circles:
            if math.hypot(sx - cx, sy - cy) - travel < reach:
                near.append(i)
                break
    return near


def may_touch_each_other(
    start: list[tuple[float, float, float]],
    end: list[tuple[float, float, float]],
    *,
    size_m: float,
) -> bool:
    """Whether any two segments could come closer than ``size_m`` (a superset test of
    :func:`vehicle_hits`, from start points and lengths)."""
    travel = [math.dist(s, e) for s, e in zip(start, end, strict=True)]
    n = len(start)
    for i in range(n):
        for j in range(i + 1, n):
            if math.dist(start[i], start[j]) - travel[i] - travel[j] < size_m:
                return True
    return False


def vehicle_hits(start: FloatArray, end: FloatArray, *, size_m: float) -> list[Collision]:
    """Pairs of vehicles that came closer than ``size_m`` while moving linearly."""
    n = len(start)
    if n < 2:
        return []
    d0 = start[:, None, :] - start[None, :, :]
    dv = (end - start)[:, None, :] - (end - start)[None, :, :]
    vv = np.einsum("ijk,ijk->ij", dv, dv)
    t = np.where(vv > 0, -np.einsum("ijk,ijk->ij", d0, dv) / np.maximum(vv, 1e-12), 0.0)
    t = np.clip(t, 0.0, 1.0)
    gap = d0 + dv * t[..., None]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap))
    iu = np.triu_indices(n, 1)
    close = dist[iu] < size_m
    out = []
    for i, j in zip(iu[0][close], iu[1][close], strict=True):
        out.append(Collision("vehicle", int(i), int(j), float(dist[i, j])))
    return out


def spread_homes(
    centre_xy: tuple[float, float], count: int, *, spacing_m: float
) -> list[tuple[float, float]]:
    """``count`` points on a square grid of ``spacing_m`` centred on ``centre_xy``."""
    side = math.ceil(math.sqrt(count))
    offset = (side - 1) / 2.0
    cx, cy = centre_xy
    return [
        (cx + (k % side - offset) * spacing_m, cy + (k // side - offset) * spacing_m)
        for k in range(count)
    ]
