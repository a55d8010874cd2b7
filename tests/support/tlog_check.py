"""What a mission's tlog says about its setpoint stream, read from the tlog alone.

For each vehicle, the *controlled* time is when it is airborne (GLOBAL_POSITION_INT
relative altitude above 1 m) in the mode that takes setpoints (OFFBOARD, GUIDED, from its
HEARTBEAT). Within it we count the ground station's SET_POSITION_TARGET_GLOBAL_INT to
that vehicle and the longest gap between two of them.

Time is the vehicle's own: the tlog's wall-clock timestamps are converted to simulated
seconds with the ratio fitted between them and the vehicle's ``time_boot_ms`` (1 for a
real autopilot, the ``--speedup`` of a simulated fleet), so nothing outside the log is
trusted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ground_station.links.flavours import mode_name
from ground_station.tlog import TlogReader, TlogStats

SETPOINT_MODES = frozenset({"OFFBOARD", "GUIDED"})
AIRBORNE_ABOVE_M = 1.0
GCS_SYSID = 255


@dataclass(frozen=True, slots=True)
class SetpointStream:
    sysid: int
    setpoints: int  # while controlled
    controlled_s: float  # simulated seconds airborne in the setpoint mode
    rate_hz: float  # setpoints per simulated second
    max_gap_s: float  # longest simulated gap between two setpoints while controlled
    time_ratio: float  # simulated seconds per wall second, fitted from the log


@dataclass(frozen=True, slots=True)
class TlogCheck:
    streams: dict[int, SetpointStream]
    stats: TlogStats
    seq_gaps: dict[int, int]  # sysid -> packets missing from its sequence numbers

    @property
    def min_rate_hz(self) -> float:
        rates = [s.rate_hz for s in self.streams.values() if s.controlled_s > 0]
        return min(rates) if rates else math.nan


def check_tlog(path: str | Path) -> TlogCheck:
    reader = TlogReader(path, decode={"HEARTBEAT", "GLOBAL_POSITION_INT",
                                      "SET_POSITION_TARGET_GLOBAL_INT"})  # fmt: skip
    mode_ok: dict[int, bool] = {}
    airborne: dict[int, bool] = {}
    controlled_since: dict[int, float | None] = {}
    controlled_total: dict[int, float] = {}
    setpoints: dict[int, int] = {}
    last_sp: dict[int, float] = {}
    max_gap: dict[int, float] = {}
    boot: dict[int, list[tuple[float, float]]] = {}
    last_seq: dict[tuple[int, int], int] = {}
    gaps: dict[int, int] = {}
    records: list[tuple[float, int, str, Any]] = []  # pymavlink messages are untyped
    for rec in reader:
        t = rec.timestamp_us * 1e-6
        sysid = rec.sysid
        if sysid != GCS_SYSID:
            key = (sysid, rec.compid)
            prev = last_seq.get(key)
            if prev is not None:
                missing = (rec.seq - prev - 1) % 256
                gaps[sysid] = gaps.get(sysid, 0) + missing
            last_seq[key] = rec.seq
        if rec.msg is not None:
            records.append((t, sysid, rec.msg.get_type(), rec.msg))
    for _t, sysid, kind, msg in records:
        if kind == "GLOBAL_POSITION_INT" and sysid != GCS_SYSID:
            boot.setdefault(sysid, []).append((_t, msg.time_boot_ms * 1e-3))
    ratio = {s: _ratio(samples) for s, samples in boot.items()}
    for t, sysid, kind, msg in records:
        if kind == "HEARTBEAT" and sysid != GCS_SYSID:
            m = msg
            if m.autopilot == 8:
                continue
            name = mode_name(m.autopilot, m.type, m.base_mode, m.custom_mode)
            mode_ok[sysid] = name in SETPOINT_MODES
        elif kind == "GLOBAL_POSITION_INT" and sysid != GCS_SYSID:
            airborne[sysid] = msg.relative_alt * 1e-3 > AIRBORNE_ABOVE_M
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT" and sysid == GCS_SYSID:
            target = msg.target_system
            if controlled_since.get(target) is not None:
                setpoints[target] = setpoints.get(target, 0) + 1
                start = max(last_sp.get(target, -math.inf), controlled_since[target] or t)
                gap = (t - start) * ratio.get(target, 1.0)
                max_gap[target] = max(max_gap.get(target, 0.0), gap)
                last_sp[target] = t
            continue
        else:
            continue
        now_controlled = mode_ok.get(sysid, False) and airborne.get(sysid, False)
        since = controlled_since.get(sysid)
        if now_controlled and since is None:
            controlled_since[sysid] = t
            last_sp.pop(sysid, None)
        elif not now_controlled and since is not None:
            controlled_total[sysid] = controlled_total.get(sysid, 0.0) + (t - since)
            tail = (t - max(last_sp.get(sysid, since), since)) * ratio.get(sysid, 1.0)
            max_gap[sysid] = max(max_gap.get(sysid, 0.0), tail)
            controlled_since[sysid] = None
    end = records[-1][0] if records else 0.0
    for sysid, since in controlled_since.items():
        if since is not None:
            controlled_total[sysid] = controlled_total.get(sysid, 0.0) + (end - since)
    streams = {}
    for sysid in sorted(set(controlled_total) | set(setpoints)):
        k = ratio.get(sysid, 1.0)
        span = controlled_total.get(sysid, 0.0) * k
        n = setpoints.get(sysid, 0)
        streams[sysid] = SetpointStream(
            sysid, n, span, n / span if span > 0 else 0.0, max_gap.get(sysid, 0.0), k
        )
    return TlogCheck(streams, reader.stats, gaps)


def _ratio(samples: list[tuple[float, float]]) -> float:
    """Slope of vehicle time over wall time (least squares); 1.0 without enough data."""
    if len(samples) < 10:
        return 1.0
    a = np.array(samples)
    wall, sim = a[:, 0] - a[0, 0], a[:, 1] - a[0, 1]
    if float(np.ptp(wall)) <= 0:
        return 1.0
    slope = float(np.polyfit(wall, sim, 1)[0])
    return slope if math.isfinite(slope) and slope > 0 else 1.0
