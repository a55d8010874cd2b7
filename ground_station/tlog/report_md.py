"""report.md from the report dict: the same facts as report.json, for people."""

from __future__ import annotations

from typing import Any

MAX_STATUSTEXT = 60


def _v(x: Any, unit: str = "") -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        x = f"{x:,.1f}" if abs(x) >= 100 else f"{x:.2f}"
    return f"{x}{unit}"


def _table(header: list[str], rows: list[list[Any]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(_v(c) for c in row) + " |" for row in rows]
    return [*out, ""]


def render(report: dict[str, Any]) -> str:
    r = report
    st = r["reader"]
    lines = [
        f"# Flight log report: {r['tlog_name']}",
        "",
        f"- Period: {r['start_utc'] or '–'} to {r['end_utc'] or '–'} ({_v(r['duration_s'], ' s')})",
        f"- Messages: {r['messages']:,} of {len(r['messages_by_type'])} types "
        f"(MAVLink 1: {r['mavlink_versions']['1']:,}, MAVLink 2: {r['mavlink_versions']['2']:,});"
        f" dialect {r['dialect']}",
        f"- Skipped by the reader: {st['bad_crc']} bad CRC, {st['garbage_bytes']} garbage bytes "
        f"({st['resyncs']} resyncs), {st['truncated']} truncated record, "
        f"{st['unknown_id']} of unknown id (kept); repaired: {st['repaired_times']} record "
        "times (implausible or out of line, taken from their neighbours)"
        + (", **empty file**" if st["empty"] else ""),
        "",
    ]
    for v in r["vehicles"]:
        lines += [f"## Vehicle {v['sysid']} ({v['autopilot']}, {v['vehicle_type']})", ""]
        lines += _table(
            [
                "flight time",
                "armed time",
                "distance",
                "max alt (rel)",
                "max alt (AMSL)",
                "max speed",
            ],
            [
                [
                    _v(v["flight_time_s"], " s"),
                    _v(v["armed_time_s"], " s"),
                    _v(v["distance_m"], " m"),
                    _v(v["max_alt_rel_m"], " m"),
                    _v(v["max_alt_amsl_m"], " m"),
                    _v(v["max_groundspeed_mps"], " m/s"),
                ]
            ],
        )
        modes = ", ".join(f"{m['mode']} ({_v(m['t_s'])} s)" for m in v["modes"]) or "–"
        arming = ", ".join(f"{a['event']} at {_v(a['t_s'])} s" for a in v["arming"]) or "–"
        b, g = v["battery"], v["gps"]
        lines += [
            f"- Modes: {modes}",
            f"- Arming: {arming}",
            f"- Battery: {_v(b['voltage_start_v'], ' V')} → {_v(b['voltage_end_v'], ' V')} "
            f"(min {_v(b['voltage_min_v'], ' V')}), remaining {_v(b['remaining_start_pct'], '%')}"
            f" → {_v(b['remaining_end_pct'], '%')}, max current {_v(b['current_max_a'], ' A')}",
            f"- GPS: {g.get('samples', 0)} samples, fix "
            + (", ".join(f"{k} {p}%" for k, p in g.get("fix_share_pct", {}).items()) or "–")
            + f"; satellites {_v(g.get('satellites_min'))}–{_v(g.get('satellites_max'))}, "
            f"HDOP min {_v(g.get('hdop_min'))}",
            "",
        ]
    if not r["vehicles"]:
        lines += ["No vehicle (no autopilot HEARTBEAT) in this log.", ""]
    lines += ["## Link quality", ""]
    for radio in r["radios"]:
        rssi, rem, noise = radio["rssi"], radio["remrssi"], radio["noise"]
        lines.append(
            f"- Radio {radio['sysid']}/{radio['compid']}: {radio['samples']} RADIO_STATUS; "
            f"rssi {rssi['min']}–{rssi['max']} (mean {_v(rssi['mean'])}), "
            f"remrssi {rem['min']}–{rem['max']}, noise {noise['min']}–{noise['max']}, "
            f"rxerrors +{radio['rxerrors_increase']}"
        )
    if not r["radios"]:
        lines.append("- No RADIO_STATUS in this log.")
    lines += ["", "Packet loss from sequence gaps, per source:", ""]
    lines += _table(
        ["sysid/compid", "packets", "lost", "loss", "duplicates"],
        [
            [
                f"{s['sysid']}/{s['compid']}",
                s["packets"],
                s["lost"],
                _v(s["loss_pct"], "%"),
                s["duplicates"],
            ]
            for s in r["sources"]
        ],
    )
    if r.get("chain"):
        lines += _chain_lines(r["chain"])
    lines += [f"## STATUSTEXT ({len(r['statustext'])})", ""]
    for s in r["statustext"][:MAX_STATUSTEXT]:
        lines.append(f"- {_v(s['t_s'])} s, {s['sysid']}/{s['compid']} {s['severity']}: {s['text']}")
    if len(r["statustext"]) > MAX_STATUSTEXT:
        lines.append(f"- … {len(r['statustext']) - MAX_STATUSTEXT} more in report.json")
    lines += ["", "## Messages by type", ""]
    lines += _table(["type", "count"], [[k, n] for k, n in r["messages_by_type"].items()])
    lines += ["## Pictures", ""] + [f"![{p}]({p})" for p in r["pictures"]] + [""]
    return "\n".join(lines)


def _chain_lines(c: dict[str, Any]) -> list[str]:
    lines = ["## Relay chain (rebuilt from the mission and positions)", ""]
    if not c.get("rebuilt"):
        return [*lines, f"Not rebuilt: {c.get('reason')}", ""]
    o = c["origin"]
    lines += [
        f"Origin {o['lat_deg']:.7f}, {o['lon_deg']:.7f} ({o['source']}); R_C "
        f"{_v(c['comm_range_m'], ' m')}; a UAV counts as Occupied after "
        f"{c['settle']['duration_s']:g} s below {c['settle']['speed_mps']:g} m/s in the air.",
        "",
    ]
    lines += _table(
        ["UAV", "x [m]", "y [m]", "z AMSL [m]", "link length [m]", "deployment time [s]"],
        [
            [u["name"], *u["actual_position"], u["link_length_m"], u["deployment_time_s"]]
            for u in c["uavs"]
        ],
    )
    t = c["totals"]
    lines += [
        f"- UAVs in the final chain: {c['uav_count']}; mean link "
        f"{_v(t['mean_link_length_m'], ' m')} excluding the last "
        f"({_v(t['mean_link_length_all_m'], ' m')} with it), "
        f"longest {_v(t['max_link_length_m'], ' m')}; complete: {c['complete']} "
        f"(deployment {_v(t['deployment_time_s'], ' s')})",
        f"- All links within range: {c['constraints']['all_links_within_range']}; reaches the "
        f"target: {c['reaches_target']} (last node {_v(c['last_node_to_target_m'], ' m')} away)",
        f"- Chain broken: {len(c['broken'])} time(s)"
        + "".join(f"; {b['start_s']}–{b['end_s']} s ({_break_cause(b)})" for b in c["broken"][:10]),
        "",
    ]
    return lines


def _break_cause(b: dict[str, Any]) -> str:
    """The hop that broke: too long, or its far end gone (silent, or no longer flying)."""
    a, z = b["worst_link"]
    if b["worst_length_m"] is None:
        return f"{z} gone"
    return f"{a}→{z} {b['worst_length_m']} m"
