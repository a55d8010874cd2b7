"""Flavour strategies: mode tables, DO_SET_MODE parameters, parameter encodings, takeoff frames."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ground_station.links.flavours import (
    ARDUPILOT,
    GENERIC,
    PX4,
    AirborneStep,
    Flavour,
    strategy_for_autopilot,
)
from ground_station.links.params import CAP_BYTEWISE, CAP_C_CAST, param_strategy

QUAD, FIXED_WING, SUB = 2, 1, 12


def px4_custom(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def test_flavour_comes_from_heartbeat_autopilot() -> None:
    assert strategy_for_autopilot(12) is PX4
    assert strategy_for_autopilot(3) is ARDUPILOT
    assert strategy_for_autopilot(0) is GENERIC


@pytest.mark.parametrize(
    ("custom", "name"),
    [
        (px4_custom(6), "OFFBOARD"),
        (px4_custom(4, 2), "AUTO.TAKEOFF"),
        (px4_custom(4, 3), "AUTO.LOITER"),
        (px4_custom(4, 6), "AUTO.LAND"),
        (px4_custom(4, 5), "AUTO.RTL"),
        (px4_custom(4, 4), "AUTO.MISSION"),
        (px4_custom(3), "POSCTL"),
        (px4_custom(1), "MANUAL"),
        (px4_custom(42), "UNKNOWN(42.0)"),
    ],
)
def test_px4_custom_mode_decoding(custom: int, name: str) -> None:
    assert PX4.mode_name(custom, QUAD) == name


@pytest.mark.parametrize(
    ("number", "name"),
    [(0, "STABILIZE"), (4, "GUIDED"), (5, "LOITER"), (6, "RTL"), (9, "LAND"), (17, "BRAKE")],
)
def test_arducopter_mode_numbers(number: int, name: str) -> None:
    assert ARDUPILOT.mode_name(number, QUAD) == name
    assert ARDUPILOT.mode_command(name, QUAD, armed=False) == (1.0, float(number), 0.0)


def test_ardupilot_table_follows_vehicle_type() -> None:
    assert ARDUPILOT.mode_name(15, FIXED_WING) == "GUIDED"
    assert ARDUPILOT.mode_name(10, FIXED_WING) == "AUTO"
    assert ARDUPILOT.mode_name(19, SUB) == "MANUAL"
    assert ARDUPILOT.mode_name(99, QUAD) == "UNKNOWN(99)"


def test_px4_do_set_mode_like_mavsdk() -> None:
    # MAVSDK starts offboard with DO_SET_MODE(129, 6, 0) on an armed vehicle.
    assert PX4.mode_command("OFFBOARD", QUAD, armed=True) == (129.0, 6.0, 0.0)
    assert PX4.mode_command("OFFBOARD", QUAD, armed=False) == (1.0, 6.0, 0.0)
    assert PX4.mode_command("AUTO.LAND", QUAD, armed=True) == (129.0, 4.0, 6.0)


def test_aliases_and_unknown_modes() -> None:
    assert PX4.canonical_mode("loiter", QUAD) == "AUTO.LOITER"
    assert PX4.canonical_mode("RTL", QUAD) == "AUTO.RTL"
    assert ARDUPILOT.canonical_mode("guided", QUAD) == "GUIDED"
    assert ARDUPILOT.canonical_mode("OFFBOARD", QUAD) == "GUIDED"
    with pytest.raises(ValueError, match="mode 'WARP' does not exist on px4; known: ACRO"):
        PX4.mode_command("WARP", QUAD, armed=False)
    with pytest.raises(ValueError, match="does not exist on generic"):
        GENERIC.mode_command("GUIDED", QUAD, armed=False)


def test_every_mode_name_round_trips() -> None:
    for strategy in (PX4, ARDUPILOT):
        for vehicle_type in (QUAD, FIXED_WING, SUB):
            for custom, name in strategy.mode_table(vehicle_type).items():
                _, p2, p3 = strategy.mode_command(name, vehicle_type, armed=False)
                wire = custom if strategy is ARDUPILOT else px4_custom(int(p2), int(p3))
                assert wire == custom
                assert strategy.mode_name(custom, vehicle_type) == name


def test_airborne_sequences() -> None:
    # PX4: setpoints stream before OFFBOARD is requested, then arm, climb in OFFBOARD.
    seq = PX4.airborne_sequence
    assert seq.index(AirborneStep.HOLD_SETPOINT) < seq.index(AirborneStep.SET_SETPOINT_MODE)
    assert seq.index(AirborneStep.SET_SETPOINT_MODE) < seq.index(AirborneStep.ARM)
    assert PX4.setpoint_mode == "OFFBOARD"
    # ArduPilot: GUIDED, arm, NAV_TAKEOFF, then targets.
    assert ARDUPILOT.airborne_sequence[:3] == (
        AirborneStep.SET_SETPOINT_MODE,
        AirborneStep.ARM,
        AirborneStep.TAKEOFF,
    )
    assert ARDUPILOT.setpoint_mode == "GUIDED"
    assert GENERIC.airborne_sequence == ()


def test_takeoff_param7_frames() -> None:
    assert PX4.takeoff_param7(30.0, 488.0) == 518.0  # AMSL
    assert ARDUPILOT.takeoff_param7(30.0, 488.0) == 30.0  # above home
    with pytest.raises(ValueError, match="home altitude is not known"):
        PX4.takeoff_param7(30.0, None)


# --- parameter encodings ---------------------------------------------------------------------


def test_px4_ints_are_bytewise_and_ardupilot_ints_are_c_cast() -> None:
    assert PX4.encode_param(1, 6) == struct.pack("<i", 1)  # 1.4e-45 as a float
    assert ARDUPILOT.encode_param(1, 6) == struct.pack("<f", 1.0)
    assert PX4.encode_param(2.5, 9) == ARDUPILOT.encode_param(2.5, 9) == struct.pack("<f", 2.5)
    assert PX4.decode_param(struct.pack("<i", -7), 6) == -7
    assert ARDUPILOT.decode_param(struct.pack("<f", -7.0), 4) == -7
    assert PX4.encode_param(200, 1) == b"\xc8\0\0\0"  # UINT8 in the float's first byte


@given(st.integers(-(2**31), 2**31 - 1))
def test_bytewise_int32_round_trip_is_exact(value: int) -> None:
    assert PX4.decode_param(PX4.encode_param(value, 6), 6) == value


@given(st.integers(-(2**24), 2**24))
def test_c_cast_round_trip_is_exact_where_a_float_holds_it(value: int) -> None:
    assert ARDUPILOT.decode_param(ARDUPILOT.encode_param(value, 6), 6) == value


@given(st.floats(allow_nan=False, allow_infinity=False, width=32))
def test_real32_round_trip(value: float) -> None:
    for s in (PX4, ARDUPILOT):
        assert s.decode_param(s.encode_param(value, 9), 9) == value


@pytest.mark.parametrize(
    ("value", "param_type", "match"),
    [
        (1.5, 6, "is not an integer"),
        (math.nan, 6, "is not an integer"),
        (300, 1, "out of range"),
        (-1, 5, "out of range"),
        (1, 8, "INT64 does not fit"),
        (1, 42, "unknown MAV_PARAM_TYPE 42"),
    ],
)
def test_bad_param_values(value: float, param_type: int, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        PX4.encode_param(value, param_type)


def test_autopilot_version_capabilities_override_the_flavour() -> None:
    assert param_strategy(ARDUPILOT, CAP_BYTEWISE).bytewise_params
    assert not param_strategy(PX4, CAP_C_CAST).bytewise_params
    assert param_strategy(PX4, None) is PX4
    assert param_strategy(PX4, 0) is PX4
    assert param_strategy(PX4, CAP_BYTEWISE).flavour is Flavour.PX4
