"""Fault injection while the fleet runs: JSON requests -> actions on one vehicle (pure).

The server reads one JSON object per datagram (or per line) on ``--control-port`` and
sends back one JSON reply. Requests:

``{"cmd": "silence", "sysid": 2}``   vehicle 2 stops sending and receiving (radio gone)
``{"cmd": "resume", "sysid": 2}``    its link comes back
``{"cmd": "kill", "sysid": 2}``      motors off now: it disarms and falls
``{"cmd": "battery", "sysid": 2, "value": 12}``  battery forced to 12 % (failsafes follow)
``{"cmd": "status"}`` / ``{"cmd": "status", "sysid": 2}``  state of every vehicle / one

Replies are ``{"ok": true, ...}`` or ``{"ok": false, "error": "what was wrong"}``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from vehicle_sim.autopilot import Autopilot
from vehicle_sim.mavlink_face import MavlinkFace


@dataclass(slots=True)
class VehicleHandle:
    """What the control interface may touch of one vehicle."""

    ap: Autopilot
    face: MavlinkFace
    silenced: bool = False


def vehicle_status(v: VehicleHandle) -> dict[str, Any]:
    ap = v.ap
    st = ap.state
    lat, lon, alt = ap.frame.to_geodetic(st.x_m, st.y_m, st.z_m)
    s = v.face.stats
    return {
        "sysid": ap.sysid,
        "mode": ap.flavour.mode_name(ap.mode),
        "armed": ap.armed,
        "silenced": v.silenced,
        "crashed": st.crashed,
        "on_ground": st.on_ground,
        "lat_deg": lat,
        "lon_deg": lon,
        "alt_amsl_m": alt,
        "position_m": [st.x_m, st.y_m, st.z_m],
        "velocity_enu_mps": [st.vx_mps, st.vy_mps, st.vz_mps],
        "battery_pct": round(100 * ap.battery_fraction(), 2),
        "collisions": ap.collisions,
        "failsafes": sorted(ap.fs_memory.active),
        "time_s": ap.now_s,
        "frames": {
            "ok": s.frames, "bad_crc": s.bad_crc, "unknown_id": s.unknown_id,
            "truncated": s.truncated, "other_target": s.other_target,
            "handler_errors": s.handler_errors, "rejected_setpoints": s.rejected_setpoints,
        },
        "signing": v.face.signing_status(),
    }  # fmt: skip


def handle(vehicles: dict[int, VehicleHandle], raw: bytes) -> dict[str, Any]:
    """One request -> one reply; never raises."""
    try:
        request = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return {"ok": False, "error": f"not a JSON object: {exc}"}
    if not isinstance(request, dict):
        return {"ok": False, "error": "not a JSON object"}
    cmd = request.get("cmd")
    sysid = request.get("sysid")
    if cmd == "status" and sysid is None:
        return {"ok": True, "vehicles": [vehicle_status(v) for v in vehicles.values()]}
    if cmd not in ("silence", "resume", "kill", "battery", "status"):
        return {"ok": False, "error": f"unknown cmd {cmd!r}; use silence, resume, kill, "
                "battery or status"}  # fmt: skip
    if not isinstance(sysid, int) or isinstance(sysid, bool) or sysid not in vehicles:
        return {"ok": False, "error": f"sysid {sysid!r} is not a vehicle (1..{len(vehicles)})"}
    v = vehicles[sysid]
    if cmd == "silence":
        v.silenced = True
    elif cmd == "resume":
        v.silenced = False
    elif cmd == "kill":
        v.ap.kill("Motors stopped (fault injection)")
    elif cmd == "battery":
        value = request.get("value")
        if (
            not isinstance(value, int | float)
            or isinstance(value, bool)
            or not math.isfinite(value)
            or not 0 <= value <= 100
        ):
            return {
                "ok": False,
                "error": f"battery value must be a percentage 0..100, got {value!r}",
            }
        v.ap.force_battery(value / 100.0)
    return {"ok": True, "vehicle": vehicle_status(v)}
