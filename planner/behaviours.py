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

from planner.params import BehaviorParams

FloatArray = npt.NDArray[np.float64]

_UP = np.array([0.0, 0.0, 1.0])
_UP.setflags(write=False)


def move_to_goal(position_m: FloatArray, goal_m: FloatArray, params: BehaviorParams) -> FloatArray:
    """``f_m2g V_m2g``: towards the goal, slowing down linearly inside ``b_m2g``."""
    delta = goal_m - position_m
    d = math.sqrt(float(delta @ delta))
    if d == 0.0:
        return np.zeros(3)
    f = params.a_m2g if d >= params.b_m2g else params.a_m2g * d / params.b_m2g
    result: FloatArray = delta * (f / d)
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
    """``sum_k f_ath V_ath``: the tangential push of every obstacle within ``b_ath`` of its wall.

    ``centers_m`` is (n, 2), ``radii_m`` (n,); vectorised over the obstacles.
    """
    if len(radii_m) == 0:
        return np.zeros(3)
    dx = centers_m[:, 0] - position_m[0]
    dy = centers_m[:, 1] - position_m[1]
    dist = np.hypot(dx, dy)
    gap = dist - radii_m - size_m
    near = gap < params.b_ath
    if not near.any():
        return np.zeros(3)
    dx, dy, dist, gap = dx[near], dy[near], dist[near], gap[near]
    cos_psi, sin_psi = math.cos(heading_rad), math.sin(heading_rad)
    # at the centre itself the direction is undefined: take the heading (finite, and
    # it still turns the UAV sideways)
    at_centre = dist == 0.0
    safe = np.where(at_centre, 1.0, dist)
    ux = np.where(at_centre, cos_psi, dx / safe)
    uy = np.where(at_centre, sin_psi, dy / safe)
    rho = ux * sin_psi - uy * cos_psi
    sense = np.where(rho < 0.0, -1.0, 1.0)  # sgn(rho), head-on (0) turns left
    f = params.a_ath * (1.0 - gap / params.b_ath)
    # Rot_z(+pi/2 s) u = s (-u_y, u_x)
    vx = float(np.sum(f * sense * -uy))
    vy = float(np.sum(f * sense * ux))
    return np.array([vx, vy, 0.0])


def avoid_uavs(
    position_m: FloatArray, others_m: FloatArray, size_m: float, params: BehaviorParams
) -> FloatArray:
    """``sum_j f_adr V_adr``: away from every other UAV within ``b_adr`` (3-D).

    ``others_m`` is (n, 3).
    """
    if len(others_m) == 0:
        return np.zeros(3)
    delta = position_m[None, :] - others_m
    dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
    gap = dist - 2.0 * size_m
    near = gap < params.b_adr
    if not near.any():
        return np.zeros(3)
    delta, dist, gap = delta[near], dist[near], gap[near]
    coincident = dist == 0.0
    # two UAVs at the same point: separate vertically (any finite choice would do)
    units = np.where(coincident[:, None], _UP, delta / np.where(coincident, 1.0, dist)[:, None])
    f = params.a_adr * (1.0 - gap / params.b_adr)
    result: FloatArray = (f[:, None] * units).sum(axis=0)
    return result


def clamp_speed(velocity_mps: FloatArray, max_speed_mps: float) -> FloatArray:
    """Scale ``velocity_mps`` down to ``max_speed_mps`` if it is faster (direction kept)."""
    speed = math.sqrt(float(velocity_mps @ velocity_mps))
    if speed <= max_speed_mps:
        return velocity_mps
    clamped: FloatArray = velocity_mps * (max_speed_mps / speed)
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
    v = (
        move_to_goal(position_m, goal_m, params)
        + avoid_obstacles(
            position_m,
            heading_rad,
            centers_m=centers_m,
            radii_m=radii_m,
            size_m=size_m,
            params=params,
        )
        + avoid_uavs(position_m, others_m, size_m, params)
    )
    return clamp_speed(v, max_speed_mps)
