"""Study files: TOML -> a validated, frozen Study (the only study-file reader).

A study names a base mission, the axes to vary (any mission key by its dotted path),
optional generated scenarios, the run kind and the metrics to keep::

    [study]
    name = "comm_range"
    mission = "../missions/paper_scenario1.toml"   # relative to this file
    seed = 2026          # the study seed: every run's seed is derived from it
    kind = "offline"
    replicates = 1       # runs per combination of axis values, each with its own seed

    [axes]
    uav.comm_range = [250.0, 275.0, 300.0, 325.0]
    mission.seed = {range = [1, 50]}       # these seeds verbatim (no derivation)
    behavior.controller = ["safe", "paper"]

    [scenarios.obstacles]    # seeded random cylinder fields (axis scenario.obstacle_field)
    fields = 10
    count = 12
    radius = [25.0, 50.0]

    [scenarios.endpoints]    # seeded random base/target pairs (axis scenario.endpoints)
    pairs = 5
    distance = 1000.0

Every problem is a :class:`StudyError`, one line ``FILE: KEY: REASON`` (exit 2), the
same form as a mission file's errors.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from planner import MissionError, parse_mission_text
from skyrelay.errors import InputError

AxisValue = bool | int | float | str
# the axes generated scenarios add to a study (their values are indices 0..n-1)
OBSTACLE_FIELD_AXIS = "scenario.obstacle_field"
ENDPOINTS_AXIS = "scenario.endpoints"
SEED_AXIS = "mission.seed"
MAX_RUNS = 1_000_000


class StudyError(InputError):
    """A study file (or a value in it) is unusable; ``str()`` is ``FILE: KEY: REASON``."""

    def __init__(self, path: str, key: str | None, reason: str) -> None:
        where = f"{path}: {key}" if key else path
        super().__init__(f"{where}: {reason}")


# What a row can keep beside its identity columns (skyrelay/sweep/runner.py fills them).
METRICS = (
    "reached_target",
    "reason",
    "uav_count",
    "relays",
    "deployment_time_s",
    "search_time_s",
    "simulated_time_s",
    "mean_link_length_m",
    "mean_link_length_all_m",
    "max_link_length_m",
    "mean_position_deviation_m",
    "mean_angle_deviation_rad",
    "all_links_within_range",
    "min_obstacle_clearance_m",
    "altitude_band_ok",
    "min_uav_separation_m",
    "watchdog_trips",
    "temporary_goals",
    "searches",
    "events",  # one column per event kind: events.<kind>
)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class StudyInfo(_Section):
    name: Annotated[str, Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.\-]+$")]
    mission: Annotated[str, Field(min_length=1)]
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 0
    kind: Literal["offline", "sil"] = "offline"
    replicates: Annotated[int, Field(ge=1, le=100_000)] = 1
    metrics: list[Literal[METRICS]] | None = None  # type: ignore[valid-type]  # a tuple of names
    description: str = ""

    @model_validator(mode="after")
    def _known_kind(self) -> StudyInfo:
        if self.kind == "sil":
            raise ValueError("kind: 'sil' runs in studies are not built yet (offline only for now)")
        return self


Area = Annotated[
    list[Annotated[float, Field(allow_inf_nan=False)]], Field(min_length=4, max_length=4)
]


def _area_ok(area: list[float] | None) -> None:
    if area is not None and (area[0] >= area[1] or area[2] >= area[3]):
        raise ValueError(f"area: [x_min, x_max, y_min, y_max] empty or inverted: {area}")


class ObstacleFields(_Section):
    fields: Annotated[int, Field(ge=1, le=100_000)]
    count: Annotated[int, Field(ge=0, le=1000)]
    radius: Annotated[list[Annotated[float, Field(gt=0, allow_inf_nan=False)]],
                      Field(min_length=2, max_length=2)]  # fmt: skip
    # kept clear around base and target beyond R + D + S
    clearance: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 20.0
    area: Area | None = None  # where centres may lie (default: the whole DEM)

    @model_validator(mode="after")
    def _band(self) -> ObstacleFields:
        if self.radius[0] > self.radius[1]:
            raise ValueError(f"radius: [min, max] inverted: {self.radius}")
        _area_ok(self.area)
        return self


class EndpointPairs(_Section):
    pairs: Annotated[int, Field(ge=1, le=100_000)]
    distance: Annotated[float, Field(gt=0, allow_inf_nan=False)]
    area: Area | None = None  # where base and target may lie (default: the whole DEM)

    @model_validator(mode="after")
    def _area(self) -> EndpointPairs:
        _area_ok(self.area)
        return self


class Scenarios(_Section):
    obstacles: ObstacleFields | None = None
    endpoints: EndpointPairs | None = None


class StudyFile(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    study: StudyInfo
    axes: dict[str, Any] = {}
    scenarios: Scenarios = Scenarios()


@dataclass(frozen=True, slots=True)
class Axis:
    """One varied key: its dotted path and its values, in order."""

    key: str
    values: tuple[AxisValue, ...]

    @property
    def numeric(self) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


@dataclass(frozen=True, slots=True)
class Study:
    name: str
    source: str  # the study file as the user named it
    seed: int
    kind: str
    replicates: int
    mission_path: Path  # absolute
    mission_text: str
    mission_data: dict[str, Any]  # the base mission's TOML, parsed
    axes: tuple[Axis, ...]  # the file's axes, then generated scenarios' index axes
    scenarios: Scenarios
    metrics: tuple[str, ...]

    @property
    def run_count(self) -> int:
        n = self.replicates
        for axis in self.axes:
            n *= len(axis.values)
        return n


def load_study(path: str | Path) -> Study:
    """Read and validate a study file and its base mission (terrain not loaded)."""
    shown = str(path)
    file_path = Path(path)
    try:
        text = file_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise StudyError(shown, None, "file not found") from None
    except IsADirectoryError:
        raise StudyError(shown, None, "is a directory, not a study file") from None
    except UnicodeDecodeError as exc:
        raise StudyError(shown, None, f"not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise StudyError(shown, None, f"cannot read: {exc.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(shown, None, f"not valid TOML: {exc}") from None
    try:
        spec = StudyFile.model_validate(data)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        key = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
        reason = str(err["msg"]).removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            reason = "unknown key"
        elif err["type"] == "missing":
            reason = "required key is missing"
        field, sep, rest = reason.partition(": ")
        if sep and field.isidentifier():
            key, reason = (f"{key}.{field}" if key else field), rest
        raise StudyError(shown, key or None, reason) from None

    mission_path = (file_path.resolve().parent / spec.study.mission).resolve()
    try:
        mission_text = mission_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise StudyError(shown, "study.mission", f"{mission_path}: {why}") from None
    try:
        parse_mission_text(mission_text, str(mission_path))
    except MissionError as exc:
        raise StudyError(shown, "study.mission", str(exc)) from None
    axes = tuple(_axes(shown, spec.axes))
    extra: list[Axis] = []
    if spec.scenarios.obstacles is not None:
        extra.append(Axis(OBSTACLE_FIELD_AXIS, tuple(range(spec.scenarios.obstacles.fields))))
    if spec.scenarios.endpoints is not None:
        extra.append(Axis(ENDPOINTS_AXIS, tuple(range(spec.scenarios.endpoints.pairs))))
    for axis in axes:
        _check_axis_free(shown, axis.key, spec.scenarios)
    metrics = spec.study.metrics
    study = Study(
        name=spec.study.name,
        source=shown,
        seed=spec.study.seed,
        kind=spec.study.kind,
        replicates=spec.study.replicates,
        mission_path=mission_path,
        mission_text=mission_text,
        mission_data=tomllib.loads(mission_text),
        axes=axes + tuple(extra),
        scenarios=spec.scenarios,
        metrics=tuple(METRICS if metrics is None else dict.fromkeys(metrics)),
    )
    if study.run_count > MAX_RUNS:
        raise StudyError(shown, "axes", f"{study.run_count} runs; a study holds at most {MAX_RUNS}")
    return study


def _check_axis_free(shown: str, key: str, scenarios: Scenarios) -> None:
    """An axis may not set what generated scenarios set (nor name their index axes)."""
    owner = None
    if key.split(".", maxsplit=1)[0] == "scenario":
        owner = "generated scenarios' index axes"
    elif scenarios.obstacles is not None and key.split(".", maxsplit=1)[0] == "obstacles":
        owner = "[scenarios.obstacles]"
    elif scenarios.endpoints is not None and key.split(".", maxsplit=1)[0] in {"base", "target"}:
        owner = "[scenarios.endpoints]"
    if owner is not None:
        raise StudyError(shown, f"axes.{key}", f"set by {owner}; not an axis too")


def _axes(shown: str, table: dict[str, Any], prefix: str = "") -> list[Axis]:
    """Flatten ``[axes]``: TOML's dotted keys nest tables; a leaf is a list of values or a
    ``{range = [first, last], step = n}`` table (integers, both ends included)."""
    out: list[Axis] = []
    for name, value in table.items():
        key = f"{prefix}{name}"
        where = f"axes.{key}"
        if isinstance(value, dict) and "range" in value:
            out.append(Axis(key, _range(shown, where, value)))
        elif isinstance(value, dict):
            if not value:
                raise StudyError(shown, where, "an empty table is not an axis")
            out.extend(_axes(shown, value, f"{key}."))
        elif isinstance(value, list):
            out.append(Axis(key, _values(shown, where, value)))
        else:
            raise StudyError(
                shown, where, f"an axis is a list of values or {{range = [a, b]}}, got {value!r}"
            )
    return out


def _values(shown: str, where: str, values: list[Any]) -> tuple[AxisValue, ...]:
    if not values:
        raise StudyError(shown, where, "no values")
    for v in values:
        if not isinstance(v, bool | int | float | str):
            raise StudyError(shown, where, f"values are numbers, strings or booleans, got {v!r}")
    if len({(type(v), v) for v in values}) != len(values):
        raise StudyError(shown, where, "a value is listed twice")
    return tuple(values)


def _range(shown: str, where: str, table: dict[str, Any]) -> tuple[int, ...]:
    unknown = set(table) - {"range", "step"}
    if unknown:
        raise StudyError(shown, f"{where}.{sorted(unknown)[0]}", "unknown key")
    bounds, step = table["range"], table.get("step", 1)
    ok = (
        isinstance(bounds, list)
        and len(bounds) == 2
        and all(isinstance(b, int) and not isinstance(b, bool) for b in bounds)
    )
    if not ok:
        raise StudyError(shown, f"{where}.range", f"[first, last] integers, got {bounds!r}")
    if not isinstance(step, int) or isinstance(step, bool) or step < 1:
        raise StudyError(shown, f"{where}.step", f"a positive integer, got {step!r}")
    first, last = bounds
    if last < first:
        raise StudyError(shown, f"{where}.range", f"last {last} is below first {first}")
    if (last - first) // step + 1 > MAX_RUNS:
        raise StudyError(shown, f"{where}.range", f"more than {MAX_RUNS} values")
    return tuple(range(first, last + 1, step))
