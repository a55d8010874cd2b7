"""Generated scenarios: seeded random base/target pairs and cylinder fields (pure numpy).

Each pair and each field is drawn from its own generator, seeded from the study seed and
its index, so scenario 3 is the same scenario in every run that uses it, whatever else
the study varies, and adding pairs or fields keeps the earlier ones.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from skyrelay.sweep.study import EndpointPairs, ObstacleFields

Point2 = tuple[float, float]
Bounds = tuple[float, float, float, float]  # x_min, x_max, y_min, y_max
TRIES_PER_ITEM = 1000


class ScenarioError(ValueError):
    """The requested scenario cannot be drawn (it does not fit the DEM); ``field`` names
    the key of its table at fault."""

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


def derive_seed(*parts: object) -> int:
    """A 63-bit seed from ``parts`` (JSON-able): the same parts, the same seed, on every
    machine and Python (no ``hash()`` randomisation)."""
    text = json.dumps(parts, sort_keys=True, separators=(",", ":"))
    digest = hashlib.blake2b(text.encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big") >> 1


@dataclass(frozen=True, slots=True)
class Cylinder:
    center: Point2
    radius: float


def endpoint_pair(
    spec: EndpointPairs,
    index: int,
    study_seed: int,
    bounds: Bounds,
    *,
    keep_out: tuple[Cylinder, ...] = (),
    inset_m: float = 0.0,
) -> tuple[Point2, Point2]:
    """Pair ``index``: a base and a target ``spec.distance`` apart, both inside ``bounds``
    shrunk by ``inset_m`` and outside every ``keep_out`` cylinder."""
    x0, x1, y0, y1 = (
        bounds[0] + inset_m,
        bounds[1] - inset_m,
        bounds[2] + inset_m,
        bounds[3] - inset_m,
    )
    if x1 <= x0 or y1 <= y0 or spec.distance > math.hypot(x1 - x0, y1 - y0):
        raise ScenarioError(
            "distance",
            f"{spec.distance:g} m does not fit the area "
            f"(x {bounds[0]:g}..{bounds[1]:g}, y {bounds[2]:g}..{bounds[3]:g})",
        )
    rng = np.random.default_rng(derive_seed("endpoints", study_seed, index))
    for _ in range(TRIES_PER_ITEM):
        bx, by = rng.uniform(x0, x1), rng.uniform(y0, y1)
        heading = rng.uniform(0.0, 2 * math.pi)
        tx, ty = bx + spec.distance * math.cos(heading), by + spec.distance * math.sin(heading)
        if not (x0 <= tx <= x1 and y0 <= ty <= y1):
            continue
        base, target = (float(bx), float(by)), (float(tx), float(ty))
        if not any(_inside(p, c) for p in (base, target) for c in keep_out):
            return base, target
    raise ScenarioError(
        "distance",
        f"no pair {spec.distance:g} m apart found clear of the obstacles in "
        f"{TRIES_PER_ITEM} tries (pair {index})",
    )


def obstacle_field(
    spec: ObstacleFields,
    index: int,
    study_seed: int,
    bounds: Bounds,
    *,
    keep_clear: tuple[Point2, ...],
    margin_m: float,
) -> tuple[Cylinder, ...]:
    """Field ``index``: ``spec.count`` cylinders inside ``bounds``, none overlapping
    another, each at least ``margin_m + spec.clearance`` from every ``keep_clear`` point
    beyond its radius (``margin_m``: the UAV's D + S, so base and target stay free)."""
    rng = np.random.default_rng(derive_seed("obstacles", study_seed, index))
    r_lo, r_hi = spec.radius
    x0, x1, y0, y1 = bounds
    if 2 * r_hi >= min(x1 - x0, y1 - y0):
        raise ScenarioError("radius", f"{r_hi:g} m cylinders do not fit the area")
    placed: list[Cylinder] = []
    keep = np.array(keep_clear, dtype=np.float64).reshape(-1, 2)
    tries = 0
    while len(placed) < spec.count:
        tries += 1
        if tries > TRIES_PER_ITEM + 100 * spec.count:
            raise ScenarioError(
                "count",
                f"placed only {len(placed)} of {spec.count} cylinders of radius "
                f"{r_lo:g}..{r_hi:g} m clear of base and target (field {index}); fewer or "
                "smaller ones fit",
            )
        r = float(rng.uniform(r_lo, r_hi))
        c = (float(rng.uniform(x0 + r, x1 - r)), float(rng.uniform(y0 + r, y1 - r)))
        if len(keep) and np.min(np.hypot(keep[:, 0] - c[0], keep[:, 1] - c[1])) <= (
            r + margin_m + spec.clearance
        ):
            continue
        if any(math.dist(c, o.center) <= r + o.radius for o in placed):
            continue
        placed.append(Cylinder(c, r))
    return tuple(placed)


def _inside(point: Point2, cylinder: Cylinder) -> bool:
    return math.dist(point, cylinder.center) <= cylinder.radius
