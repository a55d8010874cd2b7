"""The study summary: intervals, groups, and a summary of any table (partial, all failed)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
from scipy.stats import binomtest

from skyrelay.sweep.summary import groups, mean_interval, wilson, write_summary


@pytest.mark.parametrize(("k", "n"), [(0, 50), (50, 50), (17, 40), (1, 1), (3, 7)])
def test_wilson_matches_scipy_and_holds_its_rate(k: int, n: int) -> None:
    rate, low, high = wilson(k, n)
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert rate == k / n
    assert low == pytest.approx(ci.low, abs=1e-12)
    assert high == pytest.approx(ci.high, abs=1e-12)
    assert low <= rate <= high


def test_mean_interval_is_students_t() -> None:
    values = [249.0, 249.5, 250.5, 251.0]
    mean, low, high = mean_interval(values)
    assert mean == 250.0
    half = 3.182446305284263 * (math.sqrt(sum((v - 250) ** 2 for v in values) / 3) / 2)
    assert (low, high) == pytest.approx((250 - half, 250 + half))
    assert mean_interval([3.0]) == (3.0, 3.0, 3.0)


def rows() -> list[dict[str, Any]]:
    out = []
    for i, (r_c, status) in enumerate(
        [(250.0, "failed"), (250.0, "failed"), (300.0, "complete"), (300.0, "error"),
         (300.0, "complete")]
    ):  # fmt: skip
        out.append({"index": i, "uav.comm_range": r_c, "status": status,
                    "reason": "fleet exhausted: all 4 UAVs" if status == "failed" else "",
                    "error": "ValueError: x" if status == "error" else "",
                    "mean_link_length_m": 290.0 + i if status == "complete" else None,
                    "deployment_time_s": 100.0 + i if status == "complete" else None})  # fmt: skip
    return out


def test_groups_pool_the_other_axes_and_leave_errors_out_of_the_rate() -> None:
    low, high = groups(rows(), "uav.comm_range")
    assert (low.value, low.runs, low.complete, low.errors) == (250.0, 2, 0, 0)
    assert low.success is not None
    assert low.success[0] == 0.0
    assert low.link is None
    assert low.deployment is None
    assert (high.runs, high.complete, high.errors) == (3, 2, 1)
    assert high.success is not None
    assert high.success[0] == 1.0  # 2 of the 2 that finished
    assert high.link is not None
    assert high.link[0] == 293.0


def test_a_partial_table_is_summarised_and_says_what_is_missing(tmp_path: Path) -> None:
    meta = {"name": "s", "source": "s.toml", "runs": 8, "columns": [],
            "axes": [{"key": "uav.comm_range", "values": [250.0, 300.0], "numeric": True},
                     {"key": "uav.count", "values": [4], "numeric": True}]}  # fmt: skip
    said = write_summary(meta, rows(), tmp_path)
    text = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "**3 missing**" in text
    assert "Fixed: `uav.count = 4`" in text
    assert "## uav.count" not in text
    assert "| 2 | fleet exhausted |" in text
    assert "| 1 | raised: ValueError |" in text
    assert (tmp_path / "success_link_uav_comm_range.png").stat().st_size > 1000
    assert any("summary.md" in line for line in said)
    # every run failed: still a summary, no plot of nothing
    failed = [r | {"status": "failed", "uav.comm_range": 250.0} for r in rows()]
    write_summary(meta | {"runs": 5}, failed, tmp_path / "f")
    assert "0 reached the area" in (tmp_path / "f" / "summary.md").read_text(encoding="utf-8")
