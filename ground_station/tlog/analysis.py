"""One pass over a tlog: counts, link statistics and each vehicle's time series.

Counts by type and by source, and packet loss from sequence numbers, come from the
splitter's arrays for every record; only the few types the report reads are decoded.
``TlogAnalysis`` holds the raw material; :mod:`ground_station.tlog.flight` turns a
vehicle's series into flight metrics.

Packet loss per (sysid, compid) stream: successive sequence numbers differing by d
(mod 256) mean d - 1 packets lost; d = 0 is a duplicate, not a loss. Runs of 256 or more
lost packets wrap around and are undercounted; no log can tell those apart.

Times: ``t`` is seconds since the log's first record (negative for records a clock set
back put earlier); the log's period is that of its believed times (the reader's judgement,
:mod:`ground_station.tlog.times`). Nothing here is sized by the period: a log that
spans years costs what its records cost.
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ground_station.links import names
from ground_station.links.tracker import Heard, Verdict, update
from ground_station.tlog.framing import FLAG_TIME_REPAIRED
from ground_station.tlog.reader import TlogChunk, TlogReader, TlogStats
from ground_station.tlog.refused import read_marks
from skyrelay.signing import Signing

FloatArray = npt.NDArray[np.float64]

DECODED = (
    "HEARTBEAT",
    "GLOBAL_POSITION_INT",
    "GPS_RAW_INT",
    "SYS_STATUS",
    "BATTERY_STATUS",
    "RADIO_STATUS",
    "STATUSTEXT",
    "EXTENDED_SYS_STATE",
    "HOME_POSITION",
)
LOSS_WINDOW_S = 10.0


@dataclass(slots=True)
class VehicleSeries:
    """Samples of one vehicle (a sysid whose autopilot sends HEARTBEATs), log-relative t."""

    sysid: int
    compid: int
    autopilot: str
    vehicle_type: str
    heartbeat: list[tuple[float, str, bool]] = field(default_factory=list)  # t, mode, armed
    position: list[tuple[float, ...]] = field(default_factory=list)  # t lat lon amsl rel vn ve
    sys_status: list[tuple[float, float, float, float]] = field(default_factory=list)  # t V A %
    battery: list[tuple[float, float, float]] = field(default_factory=list)  # t, %, mAh
    gps: list[tuple[float, int, float, float]] = field(default_factory=list)  # t fix sats hdop
    landed: list[tuple[float, int]] = field(default_factory=list)
    home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
    # t, the vehicle's own clock (GLOBAL_POSITION_INT time_boot_ms) in s: a SIL fleet's
    # clock runs --speedup times faster than the log's
    clock: list[tuple[float, float]] = field(default_factory=list)
    # the vehicle as the ground station's one tracker hears it: the samples above are
    # read from it, so a value no vehicle can have never enters a report
    heard: Heard = field(init=False)

    def __post_init__(self) -> None:
        self.heard = Heard(self.sysid)

    def positions(self) -> FloatArray:
        """(n, 7) array: t, lat_deg, lon_deg, alt_amsl_m, alt_rel_m, vn_mps, ve_mps."""
        return np.asarray(self.position, np.float64).reshape(-1, 7)


@dataclass(slots=True)
class RadioSeries:
    """RADIO_STATUS samples from one radio: t, rssi, remrssi, noise, remnoise, rxerrors, fixed."""

    sysid: int
    compid: int
    samples: list[tuple[float, int, int, int, int, int, int]] = field(default_factory=list)

    def array(self) -> FloatArray:
        return np.asarray(self.samples, np.float64).reshape(-1, 7)


@dataclass(frozen=True, slots=True)
class StreamLoss:
    sysid: int
    compid: int
    packets: int
    lost: int
    duplicates: int
    windows_t_s: FloatArray  # start of each LOSS_WINDOW_S window
    windows_loss_pct: FloatArray  # NaN where the stream was silent

    @property
    def loss_pct(self) -> float:
        total = self.packets + self.lost
        return 100.0 * self.lost / total if total else 0.0


@dataclass(slots=True)
class TlogAnalysis:
    path: str
    size_bytes: int
    dialect: str
    stats: TlogStats = field(default_factory=TlogStats)
    first_us: int | None = None  # the earliest believed time (None: no time believed)
    last_us: int | None = None  # the latest
    base_us: int = 0  # the first record's time: t = 0
    by_type: Counter[str] = field(default_factory=Counter)
    versions: Counter[int] = field(default_factory=Counter)
    streams: list[StreamLoss] = field(default_factory=list)
    vehicles: dict[int, VehicleSeries] = field(default_factory=dict)
    radios: dict[tuple[int, int], RadioSeries] = field(default_factory=dict)
    statustext: list[dict[str, Any]] = field(default_factory=list)
    signing: dict[str, int] | None = None  # with a key: frames believed and refused by reason
    refused: int = 0  # records the ground station marked refused (mission.tlog.refused)

    @property
    def duration_s(self) -> float:
        if self.first_us is None or self.last_us is None:
            return 0.0
        return (self.last_us - self.first_us) * 1e-6

    @property
    def end_t_s(self) -> float:
        """``t`` of the log's latest believed time (its end)."""
        return 0.0 if self.last_us is None else (self.last_us - self.base_us) * 1e-6


def analyse(
    path: str | os.PathLike[str], *, dialect: str = "ardupilotmega", signing: Signing | None = None
) -> TlogAnalysis:
    """Read ``path`` once and gather everything the report needs. A record the ground
    station marked refused (``refused.py``) feeds no vehicle's series; with ``signing``
    every frame's signature is checked, in order, and one not believed (unsigned, wrongly
    signed, replayed) feeds none either."""
    reader = TlogReader(path, dialect=dialect)
    refused = np.array(sorted(read_marks(path)), np.int64)
    decoded_ids = np.array(sorted(reader.dialect.ids_of(list(DECODED))), np.int32)
    result = TlogAnalysis(path=os.fspath(path), size_bytes=os.path.getsize(path), dialect=dialect)
    ids: list[npt.NDArray[np.int32]] = []
    keys: list[npt.NDArray[np.int64]] = []
    seqs: list[npt.NDArray[np.uint8]] = []
    times: list[npt.NDArray[np.int64]] = []
    v2 = 0
    base: int | None = None
    for chunk, scanned in reader.scan(DECODED):
        records = scanned
        if base is None:
            base = result.base_us = int(chunk.timestamps_us[0])
        believed = chunk.timestamps_us[(chunk.flags & FLAG_TIME_REPAIRED) == 0]
        if believed.size:
            lo, hi = int(believed.min()), int(believed.max())
            result.first_us = lo if result.first_us is None else min(result.first_us, lo)
            result.last_us = hi if result.last_us is None else max(result.last_us, hi)
        ids.append(chunk.msgids)
        keys.append(chunk.sysids.astype(np.int64) * 256 + chunk.compids)
        seqs.append(chunk.seqs)
        times.append(chunk.timestamps_us)
        v2 += int(np.count_nonzero(chunk.flags & 4))
        believed_rows = None
        if refused.size:
            marked = np.isin(chunk.offset + chunk.starts, refused)
            result.refused += int(np.count_nonzero(marked))
            believed_rows = ~marked
        if signing is not None:
            signed_ok = _believed(chunk, signing)
            believed_rows = signed_ok if believed_rows is None else believed_rows & signed_ok
        if believed_rows is not None:
            rows = np.flatnonzero(np.isin(chunk.msgids, decoded_ids))
            records = [r for r, ok in zip(records, believed_rows[rows].tolist(), strict=True) if ok]
        for rec in records:
            _take(result, rec.msg, rec.sysid, rec.compid, (rec.timestamp_us - base) * 1e-6)
    result.stats = reader.stats
    if signing is not None:
        result.signing = signing.counts()
    if not ids:
        return result
    all_ids = np.concatenate(ids)
    counts = np.bincount(all_ids) if all_ids.size else np.zeros(0, np.int64)
    for msgid in np.flatnonzero(counts).tolist():
        result.by_type[reader.dialect.type_name(msgid)] = int(counts[msgid])
    result.versions[2] = v2
    result.versions[1] = int(all_ids.size) - v2
    rel_s = ((np.concatenate(times) - result.base_us) * 1e-6).astype(np.float64)
    result.streams = _stream_losses(np.concatenate(keys), np.concatenate(seqs), rel_s)
    return result


def _believed(chunk: TlogChunk, signing: Signing) -> npt.NDArray[np.bool_]:
    """Row i: whether the chunk's frame i passes ``signing``'s check (in log order)."""
    ok = np.ones(len(chunk), np.bool_)
    for i, (msgid, sysid, compid) in enumerate(
        zip(chunk.msgids.tolist(), chunk.sysids.tolist(), chunk.compids.tolist(), strict=True)
    ):
        ok[i] = signing.check(chunk.packet(i), sysid, compid, msgid) is None
    return ok


def _take(result: TlogAnalysis, m: Any, sysid: int, compid: int, t: float) -> None:
    """Route one decoded message into the series it feeds (a dispatch on its type)."""
    if m is None:
        return
    kind = m.get_type()
    if kind == "STATUSTEXT":
        text = m.text.decode("utf-8", "replace") if isinstance(m.text, bytes) else str(m.text)
        result.statustext.append(
            {
                "t_s": round(t, 3),
                "sysid": sysid,
                "compid": compid,
                "severity": names.severity_name(m.severity),
                "text": text.rstrip("\x00"),
            }
        )
        return
    if kind == "RADIO_STATUS":
        radio = result.radios.setdefault((sysid, compid), RadioSeries(sysid, compid))
        radio.samples.append((t, m.rssi, m.remrssi, m.noise, m.remnoise, m.rxerrors, m.fixed))
        return
    vehicle = result.vehicles.get(sysid)
    if kind == "HEARTBEAT" and names.is_autopilot(m.autopilot) and vehicle is None:
        vehicle = result.vehicles[sysid] = VehicleSeries(
            sysid, compid, names.autopilot_name(m.autopilot), names.vehicle_type_name(m.type)
        )
    if vehicle is None:
        return
    # what the tracker keeps no state of: the vehicle's clock, the energy used
    if kind == "GLOBAL_POSITION_INT" and compid == vehicle.compid:
        vehicle.clock.append((t, m.time_boot_ms / 1e3))
    elif kind == "BATTERY_STATUS" and m.id == 0 and compid == vehicle.compid:
        vehicle.battery.append(
            (
                t,
                np.nan if m.battery_remaining == -1 else float(m.battery_remaining),
                np.nan if m.current_consumed == -1 else float(m.current_consumed),
            )
        )
    before = vehicle.heard
    h, verdict, _ = update(before, m, now_s=t)
    vehicle.heard = h
    if verdict is not Verdict.CHANGED:
        return
    if kind == "HEARTBEAT":
        vehicle.heartbeat.append((t, h.mode, h.armed))
    elif kind == "GLOBAL_POSITION_INT" and h.position is not before.position:
        p, v = h.position, h.velocity_ned_mps
        assert p is not None
        assert v is not None
        vehicle.position.append((t, p.lat_deg, p.lon_deg, p.alt_amsl_m, p.alt_rel_m, v[0], v[1]))
    elif kind == "SYS_STATUS" and h.battery is not None:
        b = h.battery
        vehicle.sys_status.append((t, _nan(b.voltage_v), _nan(b.current_a), _nan(b.remaining_pct)))
    elif kind == "GPS_RAW_INT" and h.gps is not None:
        g = h.gps
        vehicle.gps.append((t, g.fix_type, _nan(g.satellites), _nan(g.eph_m)))
    elif kind == "EXTENDED_SYS_STATE" and h.landed_state is not None:
        vehicle.landed.append((t, h.landed_state))
    elif kind == "HOME_POSITION" and vehicle.home is None and h.home is not None:
        vehicle.home = (h.home.lat_deg, h.home.lon_deg, h.home.alt_amsl_m)


def _nan(value: float | None) -> float:
    return np.nan if value is None else float(value)


def _stream_losses(
    keys: npt.NDArray[np.int64], seqs: npt.NDArray[np.uint8], t_s: FloatArray
) -> list[StreamLoss]:
    order = np.argsort(keys, kind="stable")  # per stream, in log order
    keys, seqs, t_s = keys[order], seqs[order].astype(np.int64), t_s[order]
    bounds = np.flatnonzero(np.diff(keys)) + 1
    # the windows that hold a record, and after each that is followed by silence a
    # silent one (NaN): as many as the records at most, whatever the log's span
    occupied = np.unique(np.floor(t_s / LOSS_WINDOW_S).astype(np.int64))
    silent_after = occupied[:-1][np.diff(occupied) > 1] + 1
    windows = np.union1d(occupied, silent_after)
    out = []
    for lo, hi in zip(np.r_[0, bounds], np.r_[bounds, keys.size], strict=True):
        s, t = seqs[lo:hi], t_s[lo:hi]
        step = (np.diff(s) % 256) if s.size > 1 else np.zeros(0, np.int64)
        lost_at = np.where(step >= 2, step - 1, 0)
        window = np.searchsorted(windows, np.floor(t / LOSS_WINDOW_S).astype(np.int64))
        got = np.bincount(window, minlength=windows.size).astype(np.float64)
        lost = np.bincount(window[1:], weights=lost_at, minlength=windows.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            pct = np.where(got > 0, 100.0 * lost / (got + lost), np.nan)
        key = int(keys[lo])
        out.append(
            StreamLoss(
                sysid=key // 256,
                compid=key % 256,
                packets=int(hi - lo),
                lost=int(lost_at.sum()),
                duplicates=int(np.count_nonzero(step == 0)),
                windows_t_s=windows.astype(np.float64) * LOSS_WINDOW_S,
                windows_loss_pct=pct,
            )
        )
    return out
