"""A study's summary: ``summary.md`` and plots, from the rows the table holds (a partial
table too: what is there is summarised, and the summary says how many runs are missing).

Per axis, every other axis pooled: the success rate (the chain reached the area) with
its 95 % Wilson interval, the mean link length of the successful runs with its 95 %
Student-t interval, and the deployment time's quartiles. Plots: success rate and mean
link against each numeric axis, and the deployment-time distribution per value of each
axis with few values (categories).
"""

from __future__ import annotations

import json
import math
import statistics
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skyrelay.errors import InputError
from skyrelay.outputs import save_figure, write_atomic

SUMMARY_NAME = "summary.md"
STUDY_NAME = "study.json"  # what --summarise needs of the study: its axes and columns
NOT_PLOTTED = {"mission.seed", "replicate"}  # axes of repetition, not of interest
MAX_CATEGORIES = 12
Z95 = 1.959963984540054


@dataclass(frozen=True, slots=True)
class Group:
    value: Any
    runs: int
    complete: int
    errors: int
    success: tuple[float, float, float] | None  # rate, low, high (None: no finished run)
    link: tuple[float, float, float] | None  # mean, low, high over complete runs
    deployment: tuple[float, float, float] | None  # quartiles over complete runs


def wilson(successes: int, n: int) -> tuple[float, float, float]:
    """The rate and its 95 % Wilson score interval."""
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return p, min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))


def mean_interval(values: list[float]) -> tuple[float, float, float]:
    """The mean and its 95 % Student-t interval (a single value: no width known)."""
    mean = statistics.fmean(values)
    if len(values) < 2:
        return mean, mean, mean
    from scipy.stats import t  # noqa: PLC0415

    half = float(t.ppf(0.975, len(values) - 1)) * statistics.stdev(values) / math.sqrt(len(values))
    return mean, mean - half, mean + half


def groups(rows: list[dict[str, Any]], axis: str) -> list[Group]:
    by_value: dict[Any, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        by_value[row.get(axis)].append(row)
    out = []
    for value in sorted(by_value, key=_order):
        members = by_value[value]
        finished = [r for r in members if r["status"] != "error"]
        done = [r for r in finished if r["status"] == "complete"]
        links = [r["mean_link_length_m"] for r in done if r.get("mean_link_length_m") is not None]
        times = [r["deployment_time_s"] for r in done if r.get("deployment_time_s") is not None]
        out.append(
            Group(
                value=value,
                runs=len(members),
                complete=len(done),
                errors=len(members) - len(finished),
                success=wilson(len(done), len(finished)) if finished else None,
                link=mean_interval(links) if links else None,
                deployment=_quartiles(times) if times else None,
            )
        )
    return out


def study_meta(study: Any, cols: list[Any]) -> dict[str, Any]:
    """What ``--summarise`` needs of a study, kept beside its table as study.json."""
    axes = [{"key": a.key, "values": list(a.values), "numeric": a.numeric} for a in study.axes]
    return {"name": study.name, "source": study.source, "runs": study.run_count,
            "axes": axes, "columns": [[c.name, c.kind] for c in cols]}  # fmt: skip


def write_summary(meta: dict[str, Any], rows: list[dict[str, Any]], out: Path) -> list[str]:
    """summary.md, study.json and the plots in ``out``; lines to print about them."""
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / STUDY_NAME, json.dumps(meta, indent=1) + "\n")
    return _write(meta, rows, out)


def summarise_folder(folder: Path) -> list[str]:
    """``--summarise DIR``: the summary of whatever table DIR holds."""
    from skyrelay.sweep.table import CSV_NAME, Column, read_csv  # noqa: PLC0415

    try:
        meta = json.loads((folder / STUDY_NAME).read_text(encoding="utf-8"))
        cols = [Column(str(name), kind) for name, kind in meta["columns"]]
    except FileNotFoundError:
        raise InputError(f"--summarise {folder}: no sweep there ({STUDY_NAME} missing)") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise InputError(f"--summarise {folder}: {STUDY_NAME} is unreadable: {exc}") from None
    path = folder / CSV_NAME
    if not path.exists():
        raise InputError(f"--summarise {folder}: no sweep there ({CSV_NAME} missing)")
    rows = sorted(read_csv(path, cols).values(), key=lambda r: r["index"])
    return _write(meta, rows, folder)


def _write(meta: dict[str, Any], rows: list[dict[str, Any]], out: Path) -> list[str]:
    total = int(meta["runs"])
    status: defaultdict[str, int] = defaultdict(int)
    for row in rows:
        status[row["status"]] += 1
    lines = [f"# Study `{meta['name']}`", "",
             f"Study file `{meta['source']}`: {total} runs; {len(rows)} in the table "
             f"({status['complete']} reached the area, {status['failed']} did not, "
             f"{status['error']} raised)"
             + (f"; **{total - len(rows)} missing** (a partial table)" if len(rows) < total else "")
             + ".", ""]  # fmt: skip
    fixed = [a for a in meta["axes"] if len(a["values"]) == 1]
    if fixed:
        lines += ["Fixed: " + ", ".join(f"`{a['key']} = {a['values'][0]}`" for a in fixed), ""]
    varied = [a for a in meta["axes"] if len(a["values"]) > 1] or meta["axes"][:1]
    pictures: list[Path] = []
    for axis in varied:
        key = axis["key"]
        if key in NOT_PLOTTED and len(varied) > 1:
            continue
        gs = groups(rows, key)
        lines += [f"## {key}", "",
                  "| value | runs | reached | success rate (95 % CI) | mean link m (95 % CI) "
                  "| deployment s (q1 / median / q3) | errors |",
                  "| --- | ---: | ---: | --- | --- | --- | ---: |"]  # fmt: skip
        for g in gs:
            lines.append(
                f"| {g.value} | {g.runs} | {g.complete} | {_ci(g.success, 100, '%')} "
                f"| {_ci(g.link, 1, '')} | {_q(g.deployment)} | {g.errors} |"
            )
        lines.append("")
        pictures += _plots(key, axis["numeric"], gs, rows, out)
    reasons: defaultdict[str, int] = defaultdict(int)
    for row in rows:
        if row["status"] == "failed":
            reasons[_reason_kind(row.get("reason") or "")] += 1
        elif row["status"] == "error":
            reasons["raised: " + (row.get("error") or "").split(":", 1)[0]] += 1
    if reasons:
        lines += ["## Why runs did not reach the area", "", "| runs | reason |", "| ---: | --- |"]
        lines += [f"| {n} | {why} |" for why, n in sorted(reasons.items(), key=lambda kv: -kv[1])]
        lines.append("")
    if pictures:
        lines += ["## Plots", ""] + [f"![{p.stem}]({p.name})" for p in pictures] + [""]
    write_atomic(out / SUMMARY_NAME, "\n".join(lines))
    said = [f"summary:  {out / SUMMARY_NAME}"]
    if pictures:
        said.append(f"plots:    {'  '.join(str(p) for p in pictures)}")
    said.append(lines[2])
    return said


def _plots(
    key: str, numeric: bool, gs: list[Group], rows: list[dict[str, Any]], out: Path
) -> list[Path]:
    from matplotlib.figure import Figure  # noqa: PLC0415  # only when plots are drawn

    made: list[Path] = []
    slug = key.replace(".", "_")
    if numeric and len(gs) >= 2 and key not in NOT_PLOTTED:
        fig = Figure(figsize=(9, 3.6), layout="constrained")
        rate_ax, link_ax = fig.subplots(1, 2)
        _errorbars(rate_ax, [(g.value, g.success) for g in gs], 100)
        rate_ax.set(xlabel=key, ylabel="success rate (%)", ylim=(-2, 102),
                    title="chain reaches the area (95 % CI)")  # fmt: skip
        _errorbars(link_ax, [(g.value, g.link) for g in gs], 1)
        link_ax.set(xlabel=key, ylabel="mean link length (m)", title="successful runs (95 % CI)")
        made.append(out / f"success_link_{slug}.png")
        save_figure(fig, made[-1], dpi=110)
    if len(gs) <= MAX_CATEGORIES:
        data = [
            [r["deployment_time_s"] for r in rows if r.get(key) == g.value
             and r["status"] == "complete" and r.get("deployment_time_s") is not None]
            for g in gs
        ]  # fmt: skip
        if any(data):
            fig = Figure(figsize=(max(4.5, 0.8 * len(gs) + 2), 3.6), layout="constrained")
            ax = fig.subplots()
            ax.boxplot([d or [math.nan] for d in data], tick_labels=[str(g.value) for g in gs])
            ax.set(xlabel=key, ylabel="deployment time (s)",
                   title="deployment time of the runs that reached the area")  # fmt: skip
            made.append(out / f"deployment_{slug}.png")
            save_figure(fig, made[-1], dpi=110)
    return made


def _errorbars(
    ax: Any, points: list[tuple[Any, tuple[float, float, float] | None]], scale: float
) -> None:
    known = [(x, v) for x, v in points if v is not None]
    if not known:
        return
    xs = [x for x, _ in known]
    ys = [v[0] * scale for _, v in known]
    lo = [max(0.0, v[0] - v[1]) * scale for _, v in known]  # rounding at a rate of 0 or 1
    hi = [max(0.0, v[2] - v[0]) * scale for _, v in known]
    ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=4)
    ax.grid(alpha=0.3)


def _reason_kind(reason: str) -> str:
    """A failure's reason without its numbers (one row per kind of failure)."""
    head = reason.split(":", 1)[0].strip()
    return head or "(no reason given)"


def _quartiles(values: list[float]) -> tuple[float, float, float]:
    if len(values) == 1:
        return values[0], values[0], values[0]
    q1, q2, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, q2, q3


def _ci(v: tuple[float, float, float] | None, scale: float, unit: str) -> str:
    if v is None:
        return "-"
    return f"{v[0] * scale:.1f}{unit} ({v[1] * scale:.1f}–{v[2] * scale:.1f})"


def _q(v: tuple[float, float, float] | None) -> str:
    return "-" if v is None else f"{v[0]:.1f} / {v[1]:.1f} / {v[2]:.1f}"


def _order(value: Any) -> tuple[int, Any]:
    if value is None:
        return (2, "")
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (0, value)
    return (1, str(value))
