"""What an offline run writes: ``report.json`` (DESIGN.md "What a run writes") and
``report.md`` (the paper's Table I layout).

Definitions, checked against the paper's Table I:

* ideal positions: ``base + u R_C i`` along the straight line from the base to the
  destination (``u`` its 3-D unit vector), the last UAV's the destination itself
  (UAV 1 of scenario 1: (405.92, 318.04) is 300 m along the line);
* target angles: ``atan2(dy, dx)`` in the horizontal plane -- ideal, of the line from
  the base to the destination (scenario 1: atan2(820 - 100, 880 - 200) = 0.8140);
  actual, of the link from the previous node to the UAV's node (scenario 1, UAV 1:
  base -> (430.38, 280.78) gives 0.6653, as in the table);
* ``link_length_m``: 3-D distance from the previous node (UAV 4 of scenario 1: 126.44);
* ``temporary_goals``: the UAV's PSO searches, plus the destination for the last UAV;
* ``search_time_s``: *simulated* time the UAV spent in Explore (flying between the
  points it searched, searches included). Table I's "searching" column is the MATLAB
  compute time of the searches, which a kinematic simulation has no use for;
* ``deployment_time_s``: simulated time from the UAV's dispatch to its Occupied event;
* ``totals.mean_link_length_m`` excludes the last link (to the destination), as the
  paper's 295 m does (``mean_link_length_all_m`` includes it); deviations are means
  over the UAVs of |actual - ideal| (3-D) and |angle actual - angle ideal|;
* ``constraints.min_obstacle_clearance_m``: the smallest horizontal distance from any
  point flown (every path sample and every segment of every simulation step) to an
  obstacle's centre, minus R + D: negative means inside;
* ``network``: the final chain as a radio network (``planner.routing`` over the
  mission's link model, ``LinkModel.from_mission``: range, ``[radio]``, terrain and
  obstacles): each chain link's usability and quality, the route from the base to every
  node (fewest hops, then best quality) with its hop count, and the nodes no route
  reaches. A live run through the network emulator adds the emulator's counters
  (``network.emulator``: packets delivered and dropped by reason, in total and per
  vehicle);
* ``run_kind``: ``offline`` (``skyrelay plan``), ``SIL`` or ``live``.

Nothing in ``report.json`` depends on the clock: the same mission and seed give the same
bytes. Floats are rounded to 4 decimals (0.1 mm), costs to 6 significant digits.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.deployment_types import EventKind, FloatArray, UavState
from planner.offline import SimulationResult
from planner.report_network import chain_network, network_markdown
from skyrelay.outputs import write_atomic

REPORT_VERSION = 1
RUN_KINDS = ("offline", "SIL", "live")


def build_report(
    result: SimulationResult,
    *,
    run_kind: str = "offline",
    emulator: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report as plain JSON-ready data; ``emulator`` is the network emulator's
    summary of a live run (JSON-ready, put under ``network.emulator`` as it is)."""
    if run_kind not in RUN_KINDS:
        raise ValueError(f"run_kind must be one of {', '.join(RUN_KINDS)}, got {run_kind!r}")
    m = result.mission
    state = result.state
    cfg = state.config
    base, target = cfg.base_m, cfg.target_m
    angle_ideal = link_angle(base, target)
    dispatched = sorted(
        (u for u in state.uavs if u.dispatched_s is not None),
        key=lambda u: (u.chain_index, u.uav_id),
    )
    holder = {owner: i + 1 for i, owner in enumerate(state.node_owner) if owner is not None}
    last_index = len(state.nodes_m)
    uavs = []
    for u in dispatched:
        index = holder.get(u.uav_id)
        uavs.append(
            _uav_entry(
                result,
                u,
                index=index,
                last_index=last_index,
                base=base,
                angle_ideal=angle_ideal,
            )
        )
    links: list[dict[str, Any]] = []
    prev_name: str | int = "base"
    prev = base
    for owner, node in zip(state.node_owner, state.nodes_m, strict=True):
        name: str | int = owner if owner is not None else "lost"
        links.append(
            {"from": prev_name, "to": name, "length_m": float(np.linalg.norm(node - prev))}
        )
        prev_name, prev = name, node
    chain = [e for e in uavs if e["chain_index"] is not None]
    lengths: list[float] = [float(link["length_m"]) for link in links]
    body = lengths[:-1] if len(lengths) > 1 else lengths
    dev_pos = [_dist(e["actual_position"], e["ideal_position"]) for e in chain]
    dev_ang = [abs(_wrap(e["target_angle_actual"] - angle_ideal)) for e in chain]
    first_dispatch = min(
        (u.dispatched_s for u in dispatched if u.dispatched_s is not None), default=None
    )
    end = state.complete_s if state.complete_s is not None else state.time_s
    clearances = list(result.min_clearance_m.values())
    min_clear = min(clearances) if clearances else math.inf
    band_lo, band_hi = cfg.uav.altitude
    agl = [float(n[2] - cfg.terrain.height_at_point(n[0], n[1])) for n in state.nodes_m]
    reason = state.reason or next(
        (e.data.get("reason", "") for e in result.events if e.kind is EventKind.MISSION_FAILED), ""
    )
    report: dict[str, Any] = {
        "report_version": REPORT_VERSION,
        "run_kind": run_kind,
        "mission": m.name,
        "seed": m.seed,
        "controller": cfg.behavior.controller,
        "uav_count": len(dispatched),
        "fleet_size": len(cfg.uav_ids),
        "reached_target": result.reached_target,
        "status": "failed" if result.timed_out else state.status.value,
        "reason": reason,
        "base_position": base,
        "target_position": target,
        "uavs": uavs,
        "links": links,
        "totals": {
            "search_time_s": sum(e["search_time_s"] or 0.0 for e in uavs),
            "deployment_time_s": None if first_dispatch is None else end - first_dispatch,
            "simulated_time_s": state.time_s,
            "mean_link_length_m": _mean(body),
            "mean_link_length_all_m": _mean(lengths),
            "mean_position_deviation_m": _mean(dev_pos),
            "mean_angle_deviation_rad": _mean(dev_ang),
        },
        "constraints": {
            "all_links_within_range": all(x <= cfg.uav.comm_range + 1e-9 for x in lengths),
            "min_obstacle_clearance_m": min_clear,
            "altitude_band_ok": all(band_lo - 1e-9 <= a <= band_hi + 1e-9 for a in agl),
            "node_agl_m": agl,
            "min_uav_separation_m": result.min_separation_m,
            "watchdog_trips": sum(u.watchdog_trips for u in dispatched),
        },
        "network": chain_network(m, state, emulator=emulator),
        "convergence": [
            {"uav": e.uav_id, "search": e.data["search"], "best_cost": list(e.data["convergence"])}
            for e in result.events
            if e.kind is EventKind.SEARCH
        ],
        "events": [
            {
                "time_s": e.time_s,
                "kind": e.kind.value,
                "uav": e.uav_id,
                "data": {k: v for k, v in e.data.items() if k != "convergence"},
            }
            for e in result.events
        ],
    }
    cleaned: dict[str, Any] = json_ready(report)
    return cleaned


def ideal_position(
    base_m: FloatArray, target_m: FloatArray, comm_range_m: float, index: int
) -> FloatArray:
    """Table I's ideal position of node ``index``: ``base + u R_C index``, at most the target."""
    line = target_m - base_m
    length = float(np.linalg.norm(line))
    along = min(comm_range_m * index, length)
    point: FloatArray = base_m + line / length * along
    return point


def link_angle(previous_m: npt.ArrayLike, node_m: npt.ArrayLike) -> float:
    """Table I's target angle: the horizontal heading of the link previous -> node."""
    a, b = np.asarray(previous_m, dtype=np.float64), np.asarray(node_m, dtype=np.float64)
    return math.atan2(float(b[1] - a[1]), float(b[0] - a[0]))


def _uav_entry(
    result: SimulationResult,
    u: UavState,
    *,
    index: int | None,
    last_index: int,
    base: FloatArray,
    angle_ideal: float,
) -> dict[str, Any]:
    cfg = result.state.config
    state = result.state
    chain_index = index if index is not None else None
    ideal = actual = angle_actual = link = None
    if index is not None:
        destination = index == last_index and u.reached_destination
        ideal = (
            cfg.target_m
            if destination
            else ideal_position(base, cfg.target_m, cfg.uav.comm_range, index)
        )
        actual = state.nodes_m[index - 1]
        prev = state.node(index - 1)
        angle_actual = link_angle(prev, actual)
        link = float(np.linalg.norm(actual - prev))
    end = u.occupied_s if u.occupied_s is not None else state.time_s
    path = result.paths_m.get(u.uav_id, np.zeros((0, 3)))
    return {
        "id": u.uav_id,
        "chain_index": chain_index,
        "state": u.phase.value,
        "ideal_position": ideal,
        "actual_position": actual,
        "target_angle_ideal": angle_ideal,
        "target_angle_actual": angle_actual,
        "search_time_s": None if u.explore_s is None else end - u.explore_s,
        "deployment_time_s": (
            None
            if u.occupied_s is None or u.dispatched_s is None
            else u.occupied_s - u.dispatched_s
        ),
        "link_length_m": link,
        "temporary_goals": len(u.temporary_goals),
        "searches": u.searches,
        "temporary_goal_points": list(u.temporary_goals),
        "min_obstacle_clearance_m": result.min_clearance_m.get(u.uav_id, math.inf),
        "watchdog_trips": u.watchdog_trips,
        "path": path,
    }


def _dist(a: list[float] | None, b: list[float] | None) -> float:
    if a is None or b is None:
        return math.nan
    return math.dist(a, b)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def _mean(values: list[float] | list[float | None]) -> float | None:
    vals = [v for v in values if v is not None and math.isfinite(v)]
    return sum(vals) / len(vals) if vals else None


def json_ready(value: Any) -> Any:
    """Plain JSON types: arrays to lists, enums to their values, non-finite floats to
    null, floats to 0.1 mm / 0.1 ms (six significant digits below 1e-3), except degrees
    (keys ending ``_deg``), which keep every digit: 1e-4 degrees of latitude is 11 m."""
    if isinstance(value, Mapping):
        return {str(k): _degrees(v) if str(k).endswith("_deg") else json_ready(v)
                for k, v in value.items()}  # fmt: skip
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        if not math.isfinite(x):
            return None
        return round(x, 4) if abs(x) >= 1e-3 or x == 0.0 else float(f"{x:.6g}")
    if hasattr(value, "value"):  # enums
        return value.value
    return value


def _degrees(value: Any) -> Any:
    if isinstance(value, float | np.floating) and not isinstance(value, bool):
        x = float(value)
        return x if math.isfinite(x) else None
    return json_ready(value)


_NUMBER_LIST = re.compile(r"\[\s+([-+0-9.eE,\s]+?)\s+\]")


def report_json(report: dict[str, Any]) -> str:
    """Indented JSON with each list of plain numbers (a point, a cost curve) on one line."""
    text = json.dumps(report, indent=1, allow_nan=False)
    text = _NUMBER_LIST.sub(lambda m: "[" + re.sub(r"\s+", " ", m.group(1)) + "]", text)
    return text + "\n"


def _fmt_point(p: list[float] | None) -> str:
    return "-" if p is None else "[" + ", ".join(f"{x:.2f}" for x in p) + "]"


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def report_markdown(report: dict[str, Any]) -> str:
    """Table I of the paper for this run, then totals and constraints."""
    t, c = report["totals"], report["constraints"]
    kind = report.get("run_kind", "offline")
    lines = [
        f"# SkyRelay {kind} run: {report['mission']} (seed {report['seed']})",
        "",
        f"Controller `{report['controller']}`; {report['uav_count']} of {report['fleet_size']} "
        f"UAVs used; destination {'reached' if report['reached_target'] else 'NOT reached'}"
        + (f" ({report['reason']})" if report["reason"] else "")
        + ".",
        "",
        "| UAV | Ideal position | Actual position | Target angle ideal (rad) "
        "| Target angle actual (rad) | Searching (s) | Deployment (s) | Link length (m) "
        "| Temporary goals |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for i, u in enumerate(report["uavs"]):
        lines.append(
            f"| {u['id']} | {_fmt_point(u['ideal_position'])} | {_fmt_point(u['actual_position'])} "
            f"| {_fmt(u['target_angle_ideal'], 4) if i == 0 else ''} "
            f"| {_fmt(u['target_angle_actual'], 4)} | {_fmt(u['search_time_s'])} "
            f"| {_fmt(u['deployment_time_s'])} | {_fmt(u['link_length_m'])} "
            f"| {u['temporary_goals']} |"
        )
    lines += [
        "",
        "Searching = simulated time in the Explore state (the paper's column is MATLAB "
        "compute time); deployment = dispatch to Occupied.",
        "",
        "| total | value |",
        "|---|---|",
        f"| mean link length, last link excluded (m) | {_fmt(t['mean_link_length_m'])} |",
        f"| mean link length, all links (m) | {_fmt(t['mean_link_length_all_m'])} |",
        f"| mean position deviation (m) | {_fmt(t['mean_position_deviation_m'])} |",
        f"| mean angle deviation (rad) | {_fmt(t['mean_angle_deviation_rad'], 4)} |",
        f"| searching, all UAVs (s) | {_fmt(t['search_time_s'])} |",
        f"| deployment, first dispatch to complete (s) | {_fmt(t['deployment_time_s'])} |",
        "",
        "| constraint | value |",
        "|---|---|",
        f"| every link within R_C | {'yes' if c['all_links_within_range'] else 'NO'} |",
        f"| min clearance to any obstacle's R + D (m) | {_fmt(c['min_obstacle_clearance_m'])} |",
        f"| every node inside the altitude band | {'yes' if c['altitude_band_ok'] else 'NO'} |",
        f"| min distance between two UAVs (m) | {_fmt(c['min_uav_separation_m'])} |",
        f"| watchdog trips | {c['watchdog_trips']} |",
        "",
    ]
    if "network" in report:
        lines += network_markdown(report["network"])
    return "\n".join(lines)


def write_report(
    result: SimulationResult,
    out_dir: Path,
    *,
    run_kind: str = "offline",
    emulator: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write report.json and report.md into ``out_dir`` (created); returns the report."""
    out_dir.mkdir(parents=True, exist_ok=True)
    report = build_report(result, run_kind=run_kind, emulator=emulator)
    write_atomic(out_dir / "report.json", report_json(report))
    write_atomic(out_dir / "report.md", report_markdown(report))
    return report
