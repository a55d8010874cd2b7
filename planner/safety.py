"""Clearance filter: the smallest change to a velocity command that keeps a UAV out of
every obstacle's ``R + D`` (and away from the hovering UAVs), whatever the behaviours ask.

For each obstacle ``k`` the gap ``h_k(P) = |P - C_k|_xy - R_k - D - h_min`` is a convex
function of the position (a distance to a point, minus a constant). Keeping

    n_k . V >= -h_k / tau          (n_k the outward unit normal, horizontal)      (1)

therefore gives, for a step of any length ``s <= tau``, ``h_k(P + s V) >= h_k(P) + s n_k . V
>= (1 - s / tau) h_k(P) >= 0`` (the first-order bound of a convex function lies below it):
the straight segment flown in one step never comes closer than ``h_min`` to the wall, and
that holds for all constraints at once. The same holds for a sphere of radius
``separation`` around another UAV that hovers (a fixed point).

The filtered command is the Euclidean projection of the desired velocity onto the
polyhedron (1) -- a tiny quadratic programme over the active constraints, solved exactly
by enumerating active sets (at most three at a time in 3-D) -- then clamped to the speed
limit. ``V = 0`` satisfies (1) whenever the UAV is outside its margins, so the set is never
empty, the projection can only shorten the command, and two obstacles whose constraints
interact are handled together rather than one after the other.

Only constraints that the speed limit could violate within ``tau`` are active
(``h_k < v_max tau``); at that distance (1) still allows every command, so switching it on
changes nothing abruptly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planner import flight_kernel as kernel

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class ClearanceFilter:
    """Parameters of the filter; ``min_gap_m`` is ``h_min``, kept beyond ``R + D``."""

    min_gap_m: float
    time_constant_s: float
    max_speed_mps: float
    separation_m: float
    # the kernel's view of the above: [min_gap, tau, horizon, separation, max_speed]
    limits: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (self.min_gap_m >= 0 and math.isfinite(self.min_gap_m)):
            raise ValueError(f"min_gap_m must be >= 0, got {self.min_gap_m}")
        if not self.time_constant_s > 0:
            raise ValueError(f"time_constant_s must be > 0, got {self.time_constant_s}")
        if not self.max_speed_mps > 0:
            raise ValueError(f"max_speed_mps must be > 0, got {self.max_speed_mps}")
        if not self.separation_m >= 0:
            raise ValueError(f"separation_m must be >= 0, got {self.separation_m}")
        limits = np.array(
            [
                self.min_gap_m,
                self.time_constant_s,
                self.horizon_m,
                self.separation_m,
                self.max_speed_mps,
            ]
        )
        limits.setflags(write=False)
        object.__setattr__(self, "limits", limits)

    @property
    def horizon_m(self) -> float:
        """Gaps below this make a constraint active."""
        return self.max_speed_mps * self.time_constant_s

    def constraints(
        self,
        position_m: FloatArray,
        centers_m: FloatArray,
        walls_m: FloatArray,
        others_m: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Active half-spaces ``normals @ V >= bounds``: obstacles (walls = R + D), then UAVs.
        A constraint whose centre the UAV is at (within 1e-9 m) has no outward direction
        and is left out."""
        centers = kernel.rows(centers_m, 2, "centers_m")
        normals, bounds = kernel.constraints(
            kernel.vector(position_m, "position_m", 3),
            centers,
            kernel.vector(walls_m, "walls_m", len(centers)),
            kernel.rows(others_m, 3, "others_m"),
            self.min_gap_m,
            self.time_constant_s,
            self.horizon_m,
            self.separation_m,
        )
        return normals, bounds

    def apply(
        self,
        desired_mps: FloatArray,
        position_m: FloatArray,
        centers_m: FloatArray,
        walls_m: FloatArray,
        others_m: FloatArray,
    ) -> FloatArray:
        """The filtered command: the projection of ``desired_mps`` onto (1), speed-clamped."""
        centers = kernel.rows(centers_m, 2, "centers_m")
        result: FloatArray = kernel.filter_velocity(
            kernel.vector(desired_mps, "desired_mps", 3),
            kernel.vector(position_m, "position_m", 3),
            centers,
            kernel.vector(walls_m, "walls_m", len(centers)),
            kernel.rows(others_m, 3, "others_m"),
            self.limits,
        )
        return result


def project(desired: FloatArray, normals: FloatArray, bounds: FloatArray) -> FloatArray:
    """Closest ``v`` to ``desired`` with ``normals @ v >= bounds`` (3-D, a few constraints).

    KKT by enumeration: the optimum is ``desired + N_A^T lam`` for the active set ``A``
    with ``N_A N_A^T lam = b_A - N_A desired``, ``lam >= 0`` and every constraint met. The
    set is searched from the empty set up to three constraints; linearly dependent sets
    are skipped. If nothing qualifies (an empty set: the UAV is already inside a margin
    and two constraints point against each other) the least-violating candidate is taken.
    """
    rows = kernel.rows(normals, 3, "normals")
    result: FloatArray = kernel.project(
        kernel.vector(desired, "desired", 3), rows, kernel.vector(bounds, "bounds", len(rows))
    )
    return result
