"""Multirotor point-mass dynamics: ``step(state, demand, dt, params, ground)`` is pure.

The model is what a position-controlled multirotor looks like from a ground station:
a cascaded controller turns a position error into a velocity demand (P gain, capped by
the horizontal speed and climb/descent limits), and the vehicle reaches that velocity
with bounded acceleration. Wind is a steady air-mass velocity plus an optional gust
sample the caller draws from a seeded generator; the controller compensates wind up to
its airspeed limit. Battery charge drains with time and with airspeed squared (induced
plus parasitic power). The ground (DEM height at the vehicle, or a flat plane) stops a
descent: a touchdown slower than ``crash_speed_mps`` is a landing, anything faster (or
a motors-off fall) is a crash.

World frame: the mission frame of DESIGN.md, x east, y north, z metres AMSL (minus the
origin's altitude, normally 0). Yaw is a compass heading: 0 north, clockwise positive.
``NaN`` in a demand axis means "not commanded".
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isnan

GRAVITY_MPS2 = 9.80665
_NAN = math.nan


@dataclass(frozen=True, slots=True)
class DynamicsParams:
    """Airframe limits; defaults are a typical 2 kg quadrotor on a 4S 5 Ah battery."""

    max_speed_h_mps: float = 15.0  # airframe limit; modes may demand less
    max_climb_mps: float = 5.0
    max_descent_mps: float = 3.0
    max_accel_h_mps2: float = 4.0
    max_accel_v_mps2: float = 3.0
    pos_gain_h_per_s: float = 0.95  # PX4 MPC_XY_P default
    pos_gain_v_per_s: float = 1.0  # PX4 MPC_Z_P default
    max_yaw_rate_dps: float = 90.0
    wind_e_mps: float = 0.0
    wind_n_mps: float = 0.0
    battery_capacity_mah: float = 5000.0
    battery_cells: int = 4
    hover_current_a: float = 15.0  # ~20 min hover on 5 Ah
    idle_current_a: float = 0.4  # avionics with motors off
    drag_current_a_per_mps2: float = 0.04  # extra current per (airspeed m/s)^2
    crash_speed_mps: float = 3.0
    terminal_speed_mps: float = 25.0  # motors-off fall

    def __post_init__(self) -> None:
        for name in (
            "max_speed_h_mps",
            "max_climb_mps",
            "max_descent_mps",
            "max_accel_h_mps2",
            "max_accel_v_mps2",
            "pos_gain_h_per_s",
            "pos_gain_v_per_s",
            "max_yaw_rate_dps",
            "battery_capacity_mah",
            "crash_speed_mps",
            "terminal_speed_mps",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        for name in ("wind_e_mps", "wind_n_mps", "hover_current_a", "idle_current_a"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        if not 1 <= self.battery_cells <= 14:
            raise ValueError(f"battery_cells must be 1..14, got {self.battery_cells}")


@dataclass(frozen=True, slots=True)
class VehicleState:
    """True kinematic state of one vehicle (world frame, SI units)."""

    x_m: float
    y_m: float
    z_m: float
    vx_mps: float = 0.0  # east
    vy_mps: float = 0.0  # north
    vz_mps: float = 0.0  # up
    yaw_rad: float = 0.0
    yaw_rate_rps: float = 0.0
    used_mah: float = 0.0
    on_ground: bool = True
    crashed: bool = False
    motors_on: bool = False


@dataclass(frozen=True, slots=True)
class Demand:
    """What the autopilot asks of the airframe for the next step (NaN = not set).

    A position axis wins over the velocity axis, which then is a feed-forward term.
    With neither, the axis brakes to zero velocity. ``max_*`` cap the mode's speeds.
    """

    motors_on: bool = False
    x_m: float = _NAN
    y_m: float = _NAN
    z_m: float = _NAN
    vx_mps: float = _NAN
    vy_mps: float = _NAN
    vz_mps: float = _NAN
    yaw_rad: float = _NAN
    yaw_rate_rps: float = _NAN
    max_speed_h_mps: float = math.inf
    max_climb_mps: float = math.inf
    max_descent_mps: float = math.inf
    # an acceleration instead of positions and velocities (an attitude and thrust
    # target), bounded like any other by the airframe's accelerations
    ax_mps2: float = _NAN
    ay_mps2: float = _NAN
    az_mps2: float = _NAN


IDLE = Demand()


def step(
    state: VehicleState,
    demand: Demand,
    dt_s: float,
    params: DynamicsParams,
    ground_m: float,
    *,
    gust_e_mps: float = 0.0,
    gust_n_mps: float = 0.0,
) -> VehicleState:
    """Advance ``state`` by ``dt_s`` seconds. Pure: same inputs, same result."""
    if state.crashed:
        return state  # wreckage does not move, and its battery is no longer our concern
    p = params
    used = state.used_mah
    vx, vy, vz = state.vx_mps, state.vy_mps, state.vz_mps
    x, y, z = state.x_m, state.y_m, state.z_m
    yaw, yaw_rate = state.yaw_rad, 0.0
    motors = demand.motors_on
    on_ground = state.on_ground
    if motors:
        if isnan(demand.ax_mps2):
            vdx, vdy, vdz = _velocity_demand(state, demand, p)
        else:
            vdx = vx + demand.ax_mps2 * dt_s
            vdy = vy + demand.ay_mps2 * dt_s
            vdz = vz + demand.az_mps2 * dt_s
        if on_ground and vdz <= 0.05:
            # resting on the ground: nothing moves until the demand lifts off
            vdx = vdy = vdz = 0.0
        ax, ay = vdx - vx, vdy - vy
        a_lim = p.max_accel_h_mps2 * dt_s
        a_h = math.hypot(ax, ay)
        if a_h > a_lim:
            ax *= a_lim / a_h
            ay *= a_lim / a_h
        vx += ax
        vy += ay
        az = vdz - vz
        av_lim = p.max_accel_v_mps2 * dt_s
        vz += max(-av_lim, min(av_lim, az))
        yaw, yaw_rate = _yaw_step(state.yaw_rad, demand, dt_s, p)
        if vz > 0.0 and on_ground:
            on_ground = False
    elif not on_ground:
        # motors off in the air: fall with drag towards terminal speed, drift stops
        vz = max(-p.terminal_speed_mps, vz - GRAVITY_MPS2 * dt_s)
        decay = max(0.0, 1.0 - 0.5 * dt_s)
        vx *= decay
        vy *= decay
    else:
        vx = vy = vz = 0.0
    # ground speed = controller's velocity; gusts push the airframe before it reacts
    x += (vx + gust_e_mps) * dt_s
    y += (vy + gust_n_mps) * dt_s
    z += vz * dt_s
    crashed = False
    if z <= ground_m and not on_ground:
        impact_mps = math.sqrt(vx * vx + vy * vy + vz * vz)
        crashed = impact_mps > p.crash_speed_mps or not motors
        z = ground_m
        vx = vy = vz = 0.0
        on_ground = True
    elif on_ground:
        z = ground_m
    # battery: motors draw hover power plus drag against the air mass
    if motors:
        air_e = vx - p.wind_e_mps
        air_n = vy - p.wind_n_mps
        current_a = p.hover_current_a + p.drag_current_a_per_mps2 * (
            air_e * air_e + air_n * air_n + vz * vz
        )
        if on_ground:
            current_a = p.idle_current_a + 0.1 * p.hover_current_a  # spinning at idle
    else:
        current_a = p.idle_current_a
    used += current_a * dt_s / 3.6  # A*s -> mAh
    return VehicleState(
        x,
        y,
        z,
        vx,
        vy,
        vz,
        yaw,
        yaw_rate,
        used,
        on_ground,
        crashed,
        motors and not crashed,
    )


def _velocity_demand(
    state: VehicleState, d: Demand, p: DynamicsParams
) -> tuple[float, float, float]:
    tx, ty = d.x_m, d.y_m
    if not isnan(tx) and not isnan(ty):
        vdx = p.pos_gain_h_per_s * (tx - state.x_m)
        vdy = p.pos_gain_h_per_s * (ty - state.y_m)
        if not isnan(d.vx_mps):
            vdx += d.vx_mps
        if not isnan(d.vy_mps):
            vdy += d.vy_mps
    else:
        vdx = d.vx_mps if not isnan(d.vx_mps) else 0.0
        vdy = d.vy_mps if not isnan(d.vy_mps) else 0.0
    # the controller compensates wind up to its airspeed limit
    limit_h = min(p.max_speed_h_mps, d.max_speed_h_mps)
    air_e, air_n = vdx - p.wind_e_mps, vdy - p.wind_n_mps
    air = math.hypot(air_e, air_n)
    if air > limit_h:
        air_e *= limit_h / air
        air_n *= limit_h / air
        vdx, vdy = air_e + p.wind_e_mps, air_n + p.wind_n_mps
    tz = d.z_m
    if not isnan(tz):
        vdz = p.pos_gain_v_per_s * (tz - state.z_m)
        if not isnan(d.vz_mps):
            vdz += d.vz_mps
    else:
        vdz = d.vz_mps if not isnan(d.vz_mps) else 0.0
    up = min(p.max_climb_mps, d.max_climb_mps)
    down = min(p.max_descent_mps, d.max_descent_mps)
    vdz = max(-down, min(up, vdz))
    return vdx, vdy, vdz


def _yaw_step(yaw: float, d: Demand, dt_s: float, p: DynamicsParams) -> tuple[float, float]:
    max_rate = math.radians(p.max_yaw_rate_dps)
    if not isnan(d.yaw_rad):
        err = (d.yaw_rad - yaw + math.pi) % (2.0 * math.pi) - math.pi
        rate = max(-max_rate, min(max_rate, 2.0 * err))
        if abs(err) < abs(rate * dt_s):
            rate = err / dt_s
    elif not isnan(d.yaw_rate_rps):
        rate = max(-max_rate, min(max_rate, d.yaw_rate_rps))
    else:
        return yaw, 0.0
    return (yaw + rate * dt_s) % (2.0 * math.pi), rate


def battery_fraction(state: VehicleState, params: DynamicsParams) -> float:
    """Remaining charge in [0, 1]."""
    return max(0.0, 1.0 - state.used_mah / params.battery_capacity_mah)


def battery_voltage_v(state: VehicleState, params: DynamicsParams) -> float:
    """Pack voltage: 4.2 V a cell full, 3.3 V empty, a little sag under load."""
    cell_v = 3.3 + 0.9 * battery_fraction(state, params)
    if state.motors_on and not state.on_ground:
        cell_v -= 0.08
    return cell_v * params.battery_cells


def battery_current_a(state: VehicleState, params: DynamicsParams) -> float:
    if not state.motors_on:
        return params.idle_current_a
    if state.on_ground:
        return params.idle_current_a + 0.1 * params.hover_current_a
    air_e = state.vx_mps - params.wind_e_mps
    air_n = state.vy_mps - params.wind_n_mps
    v2 = air_e * air_e + air_n * air_n + state.vz_mps * state.vz_mps
    return params.hover_current_a + params.drag_current_a_per_mps2 * v2


def attitude_rad(state: VehicleState, params: DynamicsParams) -> tuple[float, float]:
    """(roll, pitch) a multirotor would show holding its airspeed against drag."""
    air_e = state.vx_mps - params.wind_e_mps
    air_n = state.vy_mps - params.wind_n_mps
    s, c = math.sin(state.yaw_rad), math.cos(state.yaw_rad)
    forward = air_n * c + air_e * s
    right = -air_n * s + air_e * c
    k = 0.02  # rad per m/s: ~17 degrees at 15 m/s
    return k * right, -k * forward
