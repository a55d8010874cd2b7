"""The paper's behaviour-based controller (Thuy et al., ICCAIS 2022, Sec. IV, eq. 10-17).

A UAV at ``P`` with heading ``psi`` steers with the weighted sum of three behaviours::

    V = f_m2g V_m2g + f_ath V_ath + f_adr V_adr                          (eq. 10)

* move to goal: ``V_m2g = (P_d - P) / d``; ``f_m2g = a_m2g`` if ``d >= b_m2g`` else
  ``a_m2g d / b_m2g``.
* avoid obstacles (vertical cylinders, centre ``C_k``, radius ``R_k``): the unit
  direction to the centre, ``u = (C_k - P)_xy / |C_k - P|_xy``, turned by a right angle
  about z towards the side the UAV is heading::

      rho = sin(gamma) = u_x sin(psi) - u_y cos(psi)
      V_ath = Rot_z(+pi/2 sgn(rho)) u

  ``f_ath = a_ath (1 - d / b_ath)`` when the gap ``d = |C_k - P|_xy - R_k - D`` to the
  wall is below ``b_ath``, else 0.
* avoid other UAVs: ``V_adr`` the unit vector away from the other UAV, ``f_adr =
  a_adr (1 - d / b_adr)`` when the gap ``d = |P_dr - P| - 2 D`` is below ``b_adr``.

Departures from the authors' code (SUMMARY.md, "Where the reference code departs"):
the directions are unit vectors, not divided by the gap, so every term is finite
everywhere, inside an obstacle too (item 3); the rotation's sense is the reference
code's, ``+pi/2 sgn(rho)`` -- the paper's printed ``-pi/2 sgn(rho)`` turns the UAV back
into the obstacle (item 6), and ``rho = 0`` (head-on) turns left so that the sum never
stalls on a tie; the command is clamped to the UAV's speed limit (item 2). Gaps are
measured to the wall (minus D), as in the reference: with ``b_ath = 15`` m a distance to
the centre would never switch the behaviour on.

Defaults (``BehaviorParams``): a_m2g = 30, b_m2g = 20, a_ath = 30, b_ath = 15, a_adr = 30,
b_adr = 20 (the paper's Sec. V).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from planner import flight_kernel as kernel
from planner.params import BehaviorParams

FloatArray = npt.NDArray[np.float64]

# The equations are computed in planner.flight_kernel (compiled: the step runs them for
# every flying UAV at every step); these are their typed, documented entry points.


def gains(params: BehaviorParams) -> FloatArray:
    """The kernel's gain vector: [a_m2g, b_m2g, a_ath, b_ath, a_adr, b_adr]."""
    return np.array(
        [params.a_m2g, params.b_m2g, params.a_ath, params.b_ath, params.a_adr, params.b_adr]
    )


def move_to_goal(position_m: FloatArray, goal_m: FloatArray, params: BehaviorParams) -> FloatArray:
    """``f_m2g V_m2g``: towards the goal, slowing down linearly inside ``b_m2g``."""
    result: FloatArray = kernel.move_to_goal(
        kernel.vector(position_m, "position_m", 3),
        kernel.vector(goal_m, "goal_m", 3),
        params.a_m2g,
        params.b_m2g,
    )
    return result


def avoid_obstacles(
    position_m: FloatArray,
    heading_rad: float,
    *,
    centers_m: FloatArray,
    radii_m: FloatArray,
    size_m: float,
    params: BehaviorParams,
) -> FloatArray:
    """``sum_k f_ath V_ath``: the tangential push of every obstacle within ``b_ath`` of its
    wall; ``centers_m`` is (n, 2), ``radii_m`` (n,). At an obstacle's centre the direction
    is the heading's (finite, and it still turns the UAV sideways)."""
    centers = kernel.rows(centers_m, 2, "centers_m")
    result: FloatArray = kernel.avoid_obstacles(
        kernel.vector(position_m, "position_m", 3),
        float(heading_rad),
        centers,
        kernel.vector(radii_m, "radii_m", len(centers)),
        float(size_m),
        params.a_ath,
        params.b_ath,
    )
    return result


def avoid_uavs(
    position_m: FloatArray, others_m: FloatArray, size_m: float, params: BehaviorParams
) -> FloatArray:
    """``sum_j f_adr V_adr``: away from every other UAV within ``b_adr`` (3-D); two UAVs at
    the same point separate vertically. ``others_m`` is (n, 3)."""
    result: FloatArray = kernel.avoid_uavs(
        kernel.vector(position_m, "position_m", 3),
        kernel.rows(others_m, 3, "others_m"),
        float(size_m),
        params.a_adr,
        params.b_adr,
    )
    return result


def clamp_speed(velocity_mps: FloatArray, max_speed_mps: float) -> FloatArray:
    """Scale ``velocity_mps`` down to ``max_speed_mps`` if it is faster (direction kept)."""
    scale = kernel.speed_scale(kernel.vector(velocity_mps, "velocity_mps", 3), max_speed_mps)
    if scale == 1.0:
        return velocity_mps
    clamped: FloatArray = velocity_mps * scale
    return clamped


def heading_of(velocity_mps: FloatArray, previous_rad: float) -> float:
    """``psi = atan2(v_y, v_x)``; a UAV without horizontal motion keeps its heading."""
    vx, vy = float(velocity_mps[0]), float(velocity_mps[1])
    if vx * vx + vy * vy < 1e-12:
        return previous_rad
    return math.atan2(vy, vx)


def paper_velocity(
    position_m: FloatArray,
    heading_rad: float,
    goal_m: FloatArray,
    *,
    centers_m: FloatArray,
    radii_m: FloatArray,
    others_m: FloatArray,
    size_m: float,
    max_speed_mps: float,
    params: BehaviorParams,
) -> FloatArray:
    """Eq. 10: the sum of the three behaviours, clamped to the speed limit."""
    centers = kernel.rows(centers_m, 2, "centers_m")
    result: FloatArray = kernel.paper_velocity(
        kernel.vector(position_m, "position_m", 3),
        float(heading_rad),
        kernel.vector(goal_m, "goal_m", 3),
        centers,
        kernel.vector(radii_m, "radii_m", len(centers)),
        kernel.rows(others_m, 3, "others_m"),
        float(size_m),
        gains(params),
        float(max_speed_mps),
    )
    return result
