"""The results table of a study: one row per run, kept as results arrive.

``results.csv`` is the journal: a header, then one line per finished run, appended and
flushed as the run's result reaches the client, so a sweep killed at any moment keeps
every run it finished (a line cut short by the kill is dropped on ``--resume``).
``results.parquet`` is the same table with its types, rewritten atomically every few
seconds and at the end; at the end both are sorted by the run's index. Types are the
study's own (:func:`columns`), so a row read back from the CSV equals the row written.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from planner import EventKind
from skyrelay.errors import InputError
from skyrelay.outputs import write_atomic
from skyrelay.sweep.expand import REPLICATE
from skyrelay.sweep.study import Study

CSV_NAME = "results.csv"
PARQUET_NAME = "results.parquet"
Kind = Literal["str", "int", "float", "bool"]

_METRIC_KINDS: dict[str, Kind] = {
    "reached_target": "bool",
    "reason": "str",
    "uav_count": "int",
    "relays": "int",
    "deployment_time_s": "float",
    "search_time_s": "float",
    "simulated_time_s": "float",
    "mean_link_length_m": "float",
    "mean_link_length_all_m": "float",
    "max_link_length_m": "float",
    "mean_position_deviation_m": "float",
    "mean_angle_deviation_rad": "float",
    "all_links_within_range": "bool",
    "min_obstacle_clearance_m": "float",
    "altitude_band_ok": "bool",
    "min_uav_separation_m": "float",
    "watchdog_trips": "int",
    "temporary_goals": "int",
    "searches": "int",
}
# columns that differ between two runs of the same study (everything else must not)
VOLATILE = ("wall_s", "worker")


class TableError(InputError):
    """A results table on disk cannot be continued (another study's, or damaged)."""


@dataclass(frozen=True, slots=True)
class Column:
    name: str
    kind: Kind


def columns(study: Study) -> list[Column]:
    """The study's columns, in order: identity, axes, metrics, then timing."""
    cols = [Column("run_id", "str"), Column("index", "int"), Column("status", "str"),
            Column("error", "str"), Column("seed", "int")]  # fmt: skip
    cols += [Column(a.key, _axis_kind(a.values)) for a in study.axes]
    if study.replicates > 1:
        cols.append(Column(REPLICATE, "int"))
    for metric in study.metrics:
        if metric == "events":
            cols += [Column(f"events.{k.value}", "int") for k in EventKind]
        else:
            cols.append(Column(metric, _METRIC_KINDS[metric]))
    cols += [Column("wall_s", "float"), Column("worker", "str")]
    return cols


def _axis_kind(values: Iterable[object]) -> Kind:
    kinds = {type(v) for v in values}
    if kinds == {bool}:
        return "bool"
    if kinds == {int}:
        return "int"
    if kinds <= {int, float}:
        return "float"
    return "str"


class ResultsTable:
    """The table in ``folder``: :meth:`open` (reads what is there), :meth:`add` per row,
    :meth:`close` at the end."""

    def __init__(self, folder: Path, cols: list[Column]) -> None:
        self.folder = folder
        self.cols = cols
        self.rows: dict[str, dict[str, Any]] = {}  # run_id -> row
        self._csv: io.TextIOWrapper | None = None
        self._writer: Any = None

    @property
    def csv_path(self) -> Path:
        return self.folder / CSV_NAME

    @property
    def parquet_path(self) -> Path:
        return self.folder / PARQUET_NAME

    def open(self, *, resume: bool) -> None:
        """Read the rows already in the folder (``resume``) or start an empty table."""
        if resume and self.csv_path.exists():
            self.rows = read_csv(self.csv_path, self.cols)
        else:
            self.rows = {}
        # the journal is rewritten whole once (dropping a torn last line), then appended
        self._write_csv(sorted(self.rows.values(), key=lambda r: r["index"]))
        self._csv = open(self.csv_path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._writer = csv.writer(self._csv, lineterminator="\n")

    def add(self, row: dict[str, Any]) -> bool:
        """Keep ``row`` (False if its run is already in the table: a run is in it once)."""
        if row["run_id"] in self.rows:
            return False
        kept = {c.name: _coerce(row.get(c.name), c.kind) for c in self.cols}
        self.rows[row["run_id"]] = kept
        assert self._csv is not None
        self._writer.writerow([_cell(kept[c.name]) for c in self.cols])
        self._csv.flush()
        return True

    def sorted_rows(self) -> list[dict[str, Any]]:
        return sorted(self.rows.values(), key=lambda r: r["index"])

    def write_parquet(self) -> None:
        write_atomic(self.parquet_path, parquet_bytes(self.sorted_rows(), self.cols))

    def close(self) -> None:
        """Both files, complete and sorted by index."""
        if self._csv is not None:
            self._csv.close()
            self._csv = None
        self._write_csv(self.sorted_rows())
        self.write_parquet()

    def _write_csv(self, rows: list[dict[str, Any]]) -> None:
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow([c.name for c in self.cols])
        for row in rows:
            writer.writerow([_cell(row[c.name]) for c in self.cols])
        write_atomic(self.csv_path, buffer.getvalue())


def read_csv(path: Path, cols: list[Column]) -> dict[str, dict[str, Any]]:
    """The rows of a results.csv by run id; ``cols`` (the study's) must be its header.
    A last line cut short is dropped; any other damage is a TableError naming the line."""
    text = path.read_text(encoding="utf-8")
    torn = bool(text) and not text.endswith("\n")
    records = list(csv.reader(io.StringIO(text)))
    if not records:
        raise TableError(f"{path}: empty (no header)")
    header = records[0]
    if header != [c.name for c in cols]:
        raise TableError(
            f"{path}: its columns are not this study's (another study, or the study file "
            "changed): use another --out"
        )
    rows: dict[str, dict[str, Any]] = {}
    body = records[1:]
    for number, record in enumerate(body, start=2):
        if len(record) != len(cols):
            if number == len(records) and torn:
                break  # the line a killed sweep was writing
            raise TableError(f"{path}: line {number}: {len(record)} fields, expected {len(cols)}")
        try:
            row = {c.name: _parse(cell, c.kind) for c, cell in zip(cols, record, strict=True)}
        except ValueError as exc:
            if number == len(records) and torn:
                break
            raise TableError(f"{path}: line {number}: {exc}") from None
        rows.setdefault(row["run_id"], row)
    return rows


def parquet_bytes(rows: list[dict[str, Any]], cols: list[Column]) -> bytes:
    import pyarrow as pa  # noqa: PLC0415  # the sweep's own dependency, loaded when writing
    import pyarrow.parquet as pq  # noqa: PLC0415

    types = {"str": pa.string(), "int": pa.int64(), "float": pa.float64(), "bool": pa.bool_()}
    schema = pa.schema([pa.field(c.name, types[c.kind]) for c in cols])
    table = pa.Table.from_pylist(rows, schema=schema)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    return bytes(sink.getvalue().to_pybytes())


def _coerce(value: Any, kind: Kind) -> Any:
    if value is None:
        return "" if kind == "str" else None  # as the CSV reads it back
    if kind == "str":
        return str(value)
    if kind == "int":
        return int(value)
    if kind == "float":
        value = float(value)
        return value if math.isfinite(value) else None
    return bool(value)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # round-trips exactly
    return str(value)


def _parse(cell: str, kind: Kind) -> Any:
    if cell == "":
        return "" if kind == "str" else None
    if kind == "str":
        return cell
    if kind == "int":
        return int(cell)
    if kind == "float":
        return float(cell)
    if cell not in {"true", "false"}:
        raise ValueError(f"{cell!r} is not true or false")
    return cell == "true"


def same_results(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Two rows equal but for their wall time and worker."""
    return {k: v for k, v in a.items() if k not in VOLATILE} == {
        k: v for k, v in b.items() if k not in VOLATILE
    }
