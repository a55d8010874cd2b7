"""Dynamics: limits, ground contact, battery, purity (no sockets, no clock)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_sim.dynamics import IDLE, Demand, DynamicsParams, VehicleState, step

P = DynamicsParams()


def fly(state: VehicleState, demand: Demand, seconds: float, ground_m: float = 0.0,
        dt_s: float = 0.05) -> VehicleState:  # fmt: skip
    for _ in range(round(seconds / dt_s)):
        state = step(state, demand, dt_s, P, ground_m)
    return state


def airborne(z_m: float = 50.0) -> VehicleState:
    return VehicleState(0.0, 0.0, z_m, on_ground=False, motors_on=True)


def test_position_demand_converges_without_overshooting_the_speed_limit() -> None:
    s = airborne()
    demand = Demand(True, 100.0, 50.0, 60.0, max_speed_h_mps=8.0)
    top = 0.0
    for _ in range(1200):
        s = step(s, demand, 0.05, P, 0.0)
        top = max(top, math.hypot(s.vx_mps, s.vy_mps))
    assert math.hypot(s.x_m - 100.0, s.y_m - 50.0) < 0.05
    assert abs(s.z_m - 60.0) < 0.05
    assert top <= 8.0 + 1e-9


def test_acceleration_and_climb_are_limited() -> None:
    s = airborne()
    s1 = step(s, Demand(True, vx_mps=10.0, vz_mps=10.0), 0.1, P, 0.0)
    assert s1.vx_mps == pytest.approx(P.max_accel_h_mps2 * 0.1)
    s2 = fly(s, Demand(True, vz_mps=10.0), 5.0)
    assert s2.vz_mps == pytest.approx(P.max_climb_mps)
    s3 = fly(s, Demand(True, vz_mps=-10.0, max_descent_mps=1.0), 5.0)
    assert s3.vz_mps == pytest.approx(-1.0)


def test_gentle_touchdown_lands_and_a_fast_one_crashes() -> None:
    s = fly(airborne(5.0), Demand(True, vz_mps=-0.7), 12.0)
    assert s.on_ground
    assert not s.crashed
    assert s.z_m == 0.0
    hard = fly(airborne(5.0), Demand(True, vx_mps=8.0, z_m=-10.0), 6.0)
    assert hard.crashed
    assert not hard.motors_on


def test_motors_off_in_the_air_falls_and_crashes() -> None:
    s = fly(airborne(40.0), IDLE, 8.0)
    assert s.crashed
    assert s.z_m == 0.0
    wreck = step(s, Demand(True, vz_mps=3.0), 0.05, P, 0.0)
    assert wreck == s  # a wreck does not fly again


def test_terrain_higher_than_the_vehicle_is_an_impact() -> None:
    s = fly(airborne(100.0), Demand(True, vx_mps=10.0, z_m=100.0), 3.0, ground_m=0.0)
    hit = step(s, Demand(True, vx_mps=10.0, z_m=100.0), 0.05, P, ground_m=120.0)
    assert hit.crashed


def test_on_the_ground_nothing_moves_until_the_demand_lifts_off() -> None:
    s = VehicleState(0.0, 0.0, 10.0, motors_on=True)
    rest = fly(s, Demand(True, 30.0, 0.0, 10.0), 2.0, ground_m=10.0)
    assert (rest.x_m, rest.z_m, rest.on_ground) == (0.0, 10.0, True)
    up = fly(s, Demand(True, 0.0, 0.0, 30.0), 20.0, ground_m=10.0)
    assert not up.on_ground
    assert up.z_m == pytest.approx(30.0, abs=0.05)


def test_battery_drains_faster_when_flying_fast() -> None:
    hover = fly(airborne(), Demand(True, 0.0, 0.0, 50.0), 60.0)
    dash = fly(airborne(), Demand(True, vx_mps=15.0, z_m=50.0), 60.0)
    idle = fly(VehicleState(0.0, 0.0, 0.0), IDLE, 60.0)
    assert idle.used_mah < hover.used_mah < dash.used_mah
    # 15 A for a minute is 250 mAh
    assert hover.used_mah == pytest.approx(15.0 * 60 / 3.6, rel=0.05)


def test_wind_is_compensated_up_to_the_airspeed_limit() -> None:
    windy = DynamicsParams(wind_e_mps=5.0, max_speed_h_mps=10.0)
    s = airborne()
    for _ in range(1200):
        s = step(s, Demand(True, -500.0, 0.0, 50.0), 0.05, windy, 0.0)
    assert s.vx_mps == pytest.approx(-5.0, abs=0.01)  # 10 m/s airspeed into 5 m/s wind


def test_nan_axes_mean_not_commanded() -> None:
    s = airborne()
    s = fly(s, Demand(True, vx_mps=3.0), 5.0)
    held = fly(s, Demand(True, math.nan, math.nan, math.nan), 5.0)
    assert abs(held.vx_mps) < 1e-9
    assert abs(held.vz_mps) < 1e-9


@given(
    x=st.floats(-1e3, 1e3), y=st.floats(-1e3, 1e3), z=st.floats(-50, 500),
    vx=st.floats(-30, 30), tx=st.floats(-1e4, 1e4) | st.just(math.nan),
    dt=st.floats(1e-3, 0.2),
)  # fmt: skip
def test_step_is_pure_and_finite(*, x: float, y: float, z: float, vx: float, tx: float,
                                 dt: float) -> None:  # fmt: skip
    s = VehicleState(x, y, z, vx_mps=vx, on_ground=False, motors_on=True)
    d = Demand(True, tx, 0.0, 100.0)
    a = step(s, d, dt, P, 0.0)
    b = step(s, d, dt, P, 0.0)
    assert a == b
    assert all(math.isfinite(v) for v in (a.x_m, a.y_m, a.z_m, a.vx_mps, a.vy_mps, a.vz_mps))
    assert a.z_m >= 0.0


def test_params_are_validated() -> None:
    with pytest.raises(ValueError, match="max_speed_h_mps"):
        DynamicsParams(max_speed_h_mps=0.0)
    with pytest.raises(ValueError, match="battery_cells"):
        DynamicsParams(battery_cells=0)
