"""Mission parameters as frozen, validated values; defaults are the paper's.

These models are both the schema of a mission file's tables (keys as in DESIGN.md, extra
keys refused, no silent type coercion: ``"300"`` is not a number) and the values the
planner passes around. Paper values come from ``shared/paper/SUMMARY.md``; where the
authors' MATLAB code differs it is said on the field.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point2 = Annotated[list[Finite], Field(min_length=2, max_length=2)]
Point3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class MissionInfo(_Section):
    name: Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.\-]+$")] = (
        "mission"
    )
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    description: str = ""


class OriginSpec(_Section):
    lat: Annotated[float, Field(ge=-90, le=90, allow_inf_nan=False)]
    lon: Annotated[float, Field(ge=-180, le=180, allow_inf_nan=False)]
    alt: Finite = 0.0


class TerrainSpec(_Section):
    dem: Annotated[str, Field(min_length=1)]
    frame: Literal["pixel", "geo"] | None = None
    grid_spacing_m: Positive | None = None
    origin: OriginSpec | None = None
    # the paper sets negative DEM heights to 0; a bathymetric DEM wants false
    clamp_negative: bool = True


class PositionSpec(_Section):
    position: Point3  # [x, y, agl]

    @model_validator(mode="after")
    def _agl_not_negative(self) -> PositionSpec:
        if self.position[2] < 0:
            raise ValueError(f"position: height above ground must be >= 0, got {self.position[2]}")
        return self


class ObstacleSpec(_Section):
    center: Point2
    radius: Positive
    # top of the cylinder above the ground at its centre; absent = as tall as the sky
    height: Positive | None = None


class FleetParams(_Section):
    """``[fleet]``: not in the paper. The MAVLink system ids of the vehicles to fly (the
    ground station adopts exactly these and ignores any other; the planner never reads
    them). Unset: the simulator's numbering in SIL, whatever answers elsewhere."""

    sysids: Annotated[list[Annotated[int, Field(ge=1, le=254)]], Field(min_length=1)] | None = None

    @model_validator(mode="after")
    def _distinct(self) -> FleetParams:
        if self.sysids is not None and len(set(self.sysids)) != len(self.sysids):
            raise ValueError(f"sysids: each system id once, got {self.sysids}")
        return self


class UavParams(_Section):
    count: Annotated[int, Field(ge=1, le=250)] = 6  # fleet size, spares included
    size: Positive = 1.0  # D
    safe_distance: NonNegative = 10.0  # S = 10 D
    comm_range: Positive = 300.0  # R_C
    sense_range: Positive = 50.0  # R_S
    max_speed: Positive = 15.0  # m/s; the reference code never clamps it
    altitude: Annotated[list[NonNegative], Field(min_length=2, max_length=2)] = [100.0, 200.0]
    # not in the paper: the charge (percent) a vehicle must have above this before a real
    # flight arms it (the ground station's pre-flight check; the way home needs the rest)
    battery_reserve_pct: Annotated[float, Field(ge=0, lt=100, allow_inf_nan=False)] = 30.0

    @model_validator(mode="after")
    def _consistent(self) -> UavParams:
        low, high = self.altitude
        if low >= high:
            raise ValueError(f"altitude: band inverted or empty: min {low} >= max {high}")
        if self.sense_range >= self.comm_range:
            raise ValueError(
                f"sense_range: {self.sense_range} must be below comm_range ({self.comm_range})"
            )
        return self

    @property
    def min_agl_m(self) -> float:
        return self.altitude[0]

    @property
    def max_agl_m(self) -> float:
        return self.altitude[1]


class PsoParams(_Section):
    population: Annotated[int, Field(ge=2, le=10_000)] = 100  # reference code: 50
    iterations: Annotated[int, Field(ge=1, le=10_000)] = 100
    inertia: Annotated[float, Field(ge=0, le=2, allow_inf_nan=False)] = 1.0  # w
    inertia_damping: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.98
    c1: NonNegative = 1.5
    c2: NonNegative = 1.5
    weights: Annotated[list[NonNegative], Field(min_length=4, max_length=4)] = [10.0, 1.0, 1.0, 1.0]
    obstacle_offset: NonNegative = 10.0  # reference: F1 adds 10 m to every radius
    max_reinit: Annotated[int, Field(ge=0, le=1000)] = 50  # reference: unbounded
    velocity_clamp: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.5  # x box size
    # not in the paper: a candidate hidden from the previous node (terrain or an obstacle
    # in the way, planner.sight) costs inf; sampling step and clearance are [radio]'s
    line_of_sight: bool = False


class RadioParams(_Section):
    """The radio between two nodes (planner.link_model); defaults = the paper's model.

    The paper's model is pure range: two nodes talk iff they are within R_C
    (``uav.comm_range``; plus ``range_margin_m``), losslessly, whatever lies between
    them. ``line_of_sight`` adds
    the terrain and the obstacle cylinders; ``model = "log_distance"`` adds a packet loss
    that rises towards R_C (log-distance path loss with log-normal fading of
    ``fading_sigma_db``, ``edge_margin_db`` of mean margin left at R_C).
    """

    model: Literal["range", "log_distance"] = "range"
    # how far beyond R_C the radio still reaches: the planner keeps its links within R_C,
    # the margin absorbs hover error and GPS quantisation of nodes planned at R_C exactly
    range_margin_m: Annotated[float, Field(ge=0, le=10_000, allow_inf_nan=False)] = 0.0
    line_of_sight: bool = False
    los_step_m: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 5.0
    los_clearance_m: Annotated[float, Field(ge=0, le=1000, allow_inf_nan=False)] = 0.0
    path_loss_exponent: Annotated[float, Field(ge=1, le=6, allow_inf_nan=False)] = 2.7
    fading_sigma_db: Annotated[float, Field(gt=0, le=30, allow_inf_nan=False)] = 4.0
    edge_margin_db: Annotated[float, Field(ge=-30, le=60, allow_inf_nan=False)] = 3.0
    hop_latency_ms: Annotated[float, Field(ge=0, le=10_000, allow_inf_nan=False)] = 0.0


class BehaviorParams(_Section):
    a_m2g: NonNegative = 30.0
    b_m2g: Positive = 20.0
    a_ath: NonNegative = 30.0
    b_ath: Positive = 15.0
    a_adr: NonNegative = 30.0
    b_adr: Positive = 20.0
    # "safe": the paper's behaviours plus a clearance filter and a no-progress watchdog;
    # "paper": the paper's controller alone (for comparison; it enters obstacles)
    controller: Literal["safe", "paper"] = "safe"


class DeploymentParams(_Section):
    explore_margin: NonNegative = (
        10.0  # explore while closer than R_C - margin to the previous node
    )
    waypoint_tolerance: Positive = 5.0  # intermediate points reached within
    node_tolerance: Positive = 20.0  # established nodes passed within


class SimulationParams(_Section):
    dt: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.05  # s, the paper's step
    max_time: Annotated[float, Field(gt=0, le=86_400, allow_inf_nan=False)] = 3600.0  # s
    path_sample: Positive = 0.5  # s between the report's path samples
