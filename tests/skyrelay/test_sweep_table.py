"""The results journal and table: typed round trips, torn lines, another study's table."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from skyrelay.sweep.table import Column, ResultsTable, TableError, read_csv

COLS = [Column("run_id", "str"), Column("index", "int"), Column("status", "str"),
        Column("error", "str"), Column("uav.comm_range", "float"),
        Column("behavior.controller", "str"), Column("reached_target", "bool"),
        Column("mean_link_length_m", "float"), Column("wall_s", "float")]  # fmt: skip


def row(i: int, **extra: Any) -> dict[str, Any]:
    base = {"run_id": f"r{i}", "index": i, "status": "complete", "error": "",
            "uav.comm_range": 250.0 + i, "behavior.controller": "safe, \"quoted\"\nline",
            "reached_target": i % 2 == 0, "mean_link_length_m": 0.1 + 1 / 3 * i,
            "wall_s": 1.5}  # fmt: skip
    return base | extra


def test_rows_read_back_equal_from_both_files(tmp_path: Path) -> None:
    table = ResultsTable(tmp_path, COLS)
    table.open(resume=False)
    rows = [row(2), row(0, mean_link_length_m=None, status="error", error="E: x"), row(1)]
    for r in rows:
        assert table.add(r)
    assert not table.add(row(1))  # a run is in the table once
    table.close()
    expected = sorted(rows, key=lambda r: r["index"])
    assert list(read_csv(table.csv_path, COLS).values()) == expected
    assert pq.read_table(table.parquet_path).to_pylist() == expected
    schema = pq.read_schema(table.parquet_path)
    assert str(schema.field("reached_target").type) == "bool"
    assert str(schema.field("index").type) == "int64"


def test_the_journal_holds_each_row_as_soon_as_it_is_added(tmp_path: Path) -> None:
    table = ResultsTable(tmp_path, COLS)
    table.open(resume=False)
    table.add(row(5))
    # another process reading now (a killed sweep's files) finds the row
    assert list(read_csv(tmp_path / "results.csv", COLS)) == ["r5"]
    table.close()


def test_resume_keeps_rows_and_drops_a_line_cut_short(tmp_path: Path) -> None:
    table = ResultsTable(tmp_path, COLS)
    table.open(resume=False)
    table.add(row(0))
    table.add(row(1))
    table._csv.close()  # type: ignore[union-attr]  # killed: no close()
    path = tmp_path / "results.csv"
    text = path.read_text(encoding="utf-8")
    path.write_text(text + "r7,7,compl", encoding="utf-8")  # a torn last line
    again = ResultsTable(tmp_path, COLS)
    again.open(resume=True)
    assert sorted(again.rows) == ["r0", "r1"]
    again.add(row(2))
    again.close()
    assert sorted(read_csv(path, COLS)) == ["r0", "r1", "r2"]


def test_another_studys_table_or_a_damaged_one_is_refused(tmp_path: Path) -> None:
    table = ResultsTable(tmp_path, COLS)
    table.open(resume=False)
    table.add(row(0))
    table.add(row(1))
    table.close()
    with pytest.raises(TableError, match="not this study's"):
        ResultsTable(tmp_path, COLS[:-1]).open(resume=True)
    path = tmp_path / "results.csv"
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    buffer = io.StringIO()
    buffer.write(lines[0] + "r9,notanumber" + "," * (len(COLS) - 2) + "\n" + "".join(lines[1:]))
    path.write_text(buffer.getvalue(), encoding="utf-8")
    with pytest.raises(TableError, match=r"results\.csv: line 2: "):
        ResultsTable(tmp_path, COLS).open(resume=True)
