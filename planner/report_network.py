"""The report's ``network`` section: the final chain as a radio network, and its tables.

The nodes are the base station and every node of the chain whose UAV holds it, in hop
order; the links and routes are ``planner.routing``'s over the mission's link model
(``LinkModel.from_mission``: R_C, ``[radio]``, the terrain and the obstacles), so a
report says what the radio of the mission makes of the chain that was flown: whether each
link is usable and how well (delivery probability per packet), the route from the base
to every node (fewest hops, then best quality) with its hop count, and who is cut off.
With the paper's pure-range radio every link within R_C is usable with quality 1.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from planner.deployment_types import DeploymentState
from planner.link_model import LinkModel
from planner.mission import Mission
from planner.routing import topology


def chain_network(
    mission: Mission, state: DeploymentState, *, emulator: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The chain's nodes (base first, then each node whose UAV holds it, in hop order) as
    a radio network under the mission's link model: links, routes, hop counts."""
    model = LinkModel.from_mission(mission)
    names: list[str | int] = ["base"]
    points = [state.config.base_m]
    for owner, node in zip(state.node_owner, state.nodes_m, strict=True):
        if owner is not None:
            names.append(owner)
            points.append(node)
    top = topology(model, np.array(points))
    routes = top.routes()
    links = [
        {
            "from": names[k - 1],
            "to": names[k],
            "length_m": float(top.distance_m[k - 1, k]),
            "usable": bool(top.usable[k - 1, k]),
            "quality": float(top.quality[k - 1, k]),
        }
        for k in range(1, len(names))
    ]
    out: dict[str, Any] = {
        "model": mission.radio.model,
        "line_of_sight": mission.radio.line_of_sight,
        "reach_m": model.reach_m,
        "links": links,
        "routes": [
            {
                "to": names[k],
                "path": [names[i] for i in r.path],
                "hops": r.hops,
                "quality": r.quality,
                "latency_s": r.latency_s,
            }
            for k, r in sorted(routes.items())
            if k > 0
        ],
        "hop_counts": {str(names[k]): r.hops for k, r in sorted(routes.items()) if k > 0},
        "unreachable": [
            {"id": names[k], "why": why.value} for k, why in sorted(top.unreachable().items())
        ],
        "connected": len(routes) == len(names),
    }
    if emulator is not None:
        out["emulator"] = emulator
    return out


def _fmt(x: float | None, digits: int = 2) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def network_markdown(net: dict[str, Any]) -> list[str]:
    sight = ", line of sight" if net["line_of_sight"] else ""
    lines = [
        f"Network ({net['model']} radio{sight}, reach {_fmt(net['reach_m'], 1)} m): "
        + ("every node is reached from the base." if net["connected"] else "NOT connected."),
        "",
        "| node | route from the base | hops | quality | latency (s) |",
        "|---|---|---|---|---|",
    ]
    for r in net["routes"]:
        path = " -> ".join(str(p) for p in r["path"])
        lines.append(
            f"| {r['to']} | {path} | {r['hops']} | {_fmt(r['quality'], 4)} "
            f"| {_fmt(r['latency_s'], 3)} |"
        )
    for u in net["unreachable"]:
        lines.append(f"| {u['id']} | none ({u['why']}) | - | - | - |")
    lines.append("")
    emulator = net.get("emulator")
    if emulator:
        lines += _emulator_markdown(emulator)
    return lines


def _emulator_markdown(emulator: dict[str, Any]) -> list[str]:
    """The emulator's counters: packets by outcome, uplink (vehicle to ground) and down."""
    outcomes = ("delivered", "range", "line_of_sight", "loss", "no_position")
    head = " | ".join(o.replace("_", " ") for o in outcomes)
    lines = [
        "Network emulator: packets by outcome (up = vehicle to ground station, down = back); "
        f"delivered without a route: {emulator.get('delivered_without_route', '-')}.",
        "",
        f"| vehicle | direction | {head} |",
        "|---|---|" + "---|" * len(outcomes),
    ]
    rows = [("all", emulator.get("totals", {}))]
    rows += [(str(v.get("id")), v) for v in emulator.get("vehicles", [])]
    for name, counters in rows:
        for direction in ("up", "down"):
            c = counters.get(direction)
            if c:
                cells = " | ".join(str(c.get(o, 0)) for o in outcomes)
                lines.append(f"| {name} | {direction} | {cells} |")
    lines.append("")
    return lines
