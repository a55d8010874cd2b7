"""Tlog frame splitter: one compiled pass over a buffer that checks every CRC.

A tlog is a sequence of records, each an 8-byte big-endian microsecond UNIX timestamp
followed by one raw MAVLink 1 (0xFE) or MAVLink 2 (0xFD) packet. There is no record
marker, so damage (a torn write, garbage spliced in, a flipped length byte) has to be
survived by resynchronising on the next *verified* packet.

Rules, applied at each record position ``p`` (the same as pymavlink on a clean log):

- a well-formed packet of a known id whose CRC (with the dialect's CRC_EXTRA) matches is
  a record, whatever its timestamp;
- a well-formed packet with a bad CRC, or of an id the dialect does not know (no
  CRC_EXTRA to check it with), is trusted for its length only when the records after it
  chain up: a verified packet, the end of the data, or ``_CHAIN_DEPTH`` well-formed
  records with plausible timestamps. Bad-CRC packets are then counted and skipped
  (up to a verified record that starts inside one: its length byte was damaged);
  unknown ids are kept (flagged) so a replay forwards them byte for byte;
- anything else starts a resynchronisation: scan byte by byte for a position whose
  packet verifies and whose timestamp is within ``_TS_WINDOW_US`` of the last good
  time, or is followed by another verified record within the window of its own; the
  bytes passed over are counted as garbage. The last good time follows the records,
  except one whose timestamp leaps out of the window while the record after it does not
  follow (a flipped bit: no CRC covers a timestamp);
- an incomplete record at the end of the data is counted as truncated.

The kernel is written for numba (``cache=True``): ~1 ns per byte of CRC, so splitting
costs far less than decoding. Positions are returned as arrays; decoding is the caller's
business and is done only for the ids it asks for.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

MAGIC_V1 = 0xFE
MAGIC_V2 = 0xFD
HEADER_V1 = 6
HEADER_V2 = 10
SIGNATURE_LEN = 13
MAX_RECORD = 8 + HEADER_V2 + 255 + 2 + SIGNATURE_LEN

# Every decision at a position looks at most this far ahead, so a non-final chunk is
# processed up to len - LOOKAHEAD and the rest carried over to the next read.
_CHAIN_DEPTH = 8
LOOKAHEAD = (_CHAIN_DEPTH + 2) * MAX_RECORD
# Resynchronisation accepts a timestamp within 3 days of the last good one (pymavlink's
# window); clean logs never need it.
_TS_WINDOW_US = 3 * 24 * 3600 * 1_000_000

# Per-record flags.
FLAG_UNKNOWN_ID = 1
FLAG_SIGNED = 2
FLAG_V2 = 4
FLAG_TIME_REPAIRED = 8  # set by ground_station.tlog.times, not by the splitter

# Indices into the counters array.
C_RECORDS = 0
C_UNKNOWN_ID = 1
C_BAD_CRC = 2
C_GARBAGE_BYTES = 3
C_RESYNCS = 4
C_TRUNCATED = 5
C_TRUNCATED_BYTES = 6
C_SIGNED = 7
N_COUNTERS = 8

# Index of the kernel's state array: 0 = last good timestamp (-1 none), 1 = resyncing.
S_LAST_TS = 0
S_RESYNC = 1

# Columns of the output arrays: int64 (start, timestamp_us), int32 (length, msgid),
# uint8 (flags, sysid, compid, seq).
O_START, O_TIMESTAMP = 0, 1
O_LENGTH, O_MSGID = 0, 1
O_FLAGS, O_SYSID, O_COMPID, O_SEQ = 0, 1, 2, 3

UInt8Array = npt.NDArray[np.uint8]
Int32Array = npt.NDArray[np.int32]
Int16Array = npt.NDArray[np.int16]
Int64Array = npt.NDArray[np.int64]


@njit(cache=True, nogil=True)
def _x25(buf: UInt8Array, start: int, stop: int, extra: int) -> int:  # pragma: no cover
    crc = 0xFFFF
    for i in range(start, stop):
        tmp = (buf[i] ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    tmp = (extra ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(cache=True, nogil=True)
def _timestamp(buf: UInt8Array, p: int) -> int:  # pragma: no cover
    ts = 0
    for i in range(8):
        ts = (ts << 8) | int(buf[p + i])
    return ts


@njit(cache=True, nogil=True)
def _frame(
    buf: UInt8Array, p: int, n: int, table: Int16Array
) -> tuple[int, int, int, int]:  # pragma: no cover
    """Classify the packet of the record at ``p``.

    Returns (status, frame_len, msgid, flags): status 0 verified, 1 bad CRC, 2 unknown
    id, 3 malformed (no magic / bad flags), 4 incomplete (runs past ``n``).
    """
    f = p + 8
    if f >= n:
        return 4, 0, 0, 0
    magic = buf[f]
    if magic == MAGIC_V1:
        if f + HEADER_V1 > n:
            return 4, 0, 0, 0
        length = HEADER_V1 + int(buf[f + 1]) + 2
        msgid = int(buf[f + 5])
        flags = 0
        sig = 0
    elif magic == MAGIC_V2:
        if f + HEADER_V2 > n:
            return 4, 0, 0, 0
        incompat = buf[f + 2]
        if incompat & 0xFE:
            return 3, 0, 0, 0
        sig = SIGNATURE_LEN if incompat & 1 else 0
        length = HEADER_V2 + int(buf[f + 1]) + 2 + sig
        msgid = int(buf[f + 7]) | (int(buf[f + 8]) << 8) | (int(buf[f + 9]) << 16)
        flags = FLAG_V2 | (FLAG_SIGNED if sig else 0)
    else:
        return 3, 0, 0, 0
    if f + length > n:
        return 4, length, msgid, flags
    extra = table[msgid] if msgid < table.shape[0] else -1
    if extra < 0:
        return 2, length, msgid, flags | FLAG_UNKNOWN_ID
    crc_at = f + length - 2 - sig
    crc = int(buf[crc_at]) | (int(buf[crc_at + 1]) << 8)
    if _x25(buf, f + 1, crc_at, extra) == crc:
        return 0, length, msgid, flags
    return 1, length, msgid, flags


@njit(cache=True, nogil=True)
def _plausible(ts: int, last_ts: int) -> bool:  # pragma: no cover
    d = ts - last_ts  # may wrap on garbage; a range test stays correct where abs() would not
    return last_ts < 0 or -_TS_WINDOW_US <= d <= _TS_WINDOW_US


@njit(cache=True, nogil=True)
def _confirms(
    buf: UInt8Array, q: int, n: int, table: Int16Array, ts: int
) -> bool:  # pragma: no cover
    """Is the record at ``q`` verified and within the window of ``ts``?"""
    if n - q < 9:
        return False
    status, _, _, _ = _frame(buf, q, n, table)
    return status == 0 and _plausible(_timestamp(buf, q), ts)


@njit(cache=True, nogil=True)
def _inner_record(  # noqa: PLR0917 - numba kernels take positional arguments only
    buf: UInt8Array, p: int, length: int, n: int, table: Int16Array, last_ts: int
) -> int:  # pragma: no cover
    """Where a verified record starts inside the bad-CRC packet of the record at ``p``
    (0: none). A flipped length byte can make a packet swallow the next record whole."""
    for q in range(p + 8 + HEADER_V1 + 2, min(p + 8 + length, n - 9)):
        if buf[q + 8] != MAGIC_V1 and buf[q + 8] != MAGIC_V2:
            continue
        status, _, _, _ = _frame(buf, q, n, table)
        if status == 0 and _plausible(_timestamp(buf, q), last_ts):
            return q
    return 0


@njit(cache=True, nogil=True)
def _chain_ok(  # noqa: PLR0917 - numba kernels take positional arguments only
    buf: UInt8Array, q: int, n: int, final: bool, table: Int16Array, last_ts: int
) -> bool:  # pragma: no cover
    """Do the records from ``q`` on look like a tlog (so the packet before was whole)?"""
    for _ in range(_CHAIN_DEPTH):
        if n - q < 9:
            return final
        status, length, _, _ = _frame(buf, q, n, table)
        if status == 0:  # a verified packet, whatever its (CRC-less) timestamp
            return True
        if status == 3:
            return False
        if status == 4:
            return final
        if not _plausible(_timestamp(buf, q), last_ts):
            return False
        q += 8 + length
    return True


@njit(cache=True, nogil=True)
def split_records(  # noqa: PLR0917 - numba kernels take positional arguments only
    buf: UInt8Array,
    start: int,
    final: bool,
    table: Int16Array,
    state: Int64Array,
    counters: Int64Array,
    out_i64: Int64Array,
    out_i32: Int32Array,
    out_u8: UInt8Array,
) -> tuple[int, int]:  # pragma: no cover
    """Split ``buf[start:]`` into records; returns (next position, records written).

    ``state`` and ``counters`` carry over between chunks. When ``final`` is false the
    scan stops ``LOOKAHEAD`` bytes before the end: the caller keeps ``buf[pos:]`` and
    calls again with more data appended.
    """
    n = buf.shape[0]
    p = start
    k = 0
    last_ts = state[S_LAST_TS]
    resync = state[S_RESYNC] != 0
    while p < n:
        if not final and p + LOOKAHEAD > n:
            break
        if resync:
            status, length, msgid, flags = _frame(buf, p, n, table)
            ts = _timestamp(buf, p)
            # within the window of the last good time, or followed by a verified record
            # in its own window (after a jump of the log's clock, or a reference time a
            # flipped timestamp had thrown off)
            if status == 0 and (
                _plausible(ts, last_ts) or _confirms(buf, p + 8 + length, n, table, ts)
            ):
                resync = False
            else:
                counters[C_GARBAGE_BYTES] += 1
                p += 1
                continue
        if n - p < 9:
            counters[C_TRUNCATED] += 1
            counters[C_TRUNCATED_BYTES] += n - p
            p = n
            break
        status, length, msgid, flags = _frame(buf, p, n, table)
        # A packet that cannot be verified is trusted only when its own timestamp is
        # plausible and the records after it chain up.
        trusted = (
            1 <= status <= 2
            and _plausible(_timestamp(buf, p), last_ts)
            and _chain_ok(buf, p + 8 + length, n, final, table, last_ts)
        )
        if status == 0 or (status == 2 and trusted):
            f = p + 8
            v2 = flags & FLAG_V2
            out_i64[k, O_START] = p
            out_i64[k, O_TIMESTAMP] = _timestamp(buf, p)
            out_i32[k, O_LENGTH] = length
            out_i32[k, O_MSGID] = msgid
            out_u8[k, O_FLAGS] = flags
            out_u8[k, O_SEQ] = buf[f + 4] if v2 else buf[f + 2]
            out_u8[k, O_SYSID] = buf[f + 5] if v2 else buf[f + 3]
            out_u8[k, O_COMPID] = buf[f + 6] if v2 else buf[f + 4]
            k += 1
            counters[C_RECORDS] += 1
            if status == 2:
                counters[C_UNKNOWN_ID] += 1
            if flags & FLAG_SIGNED:
                counters[C_SIGNED] += 1
            # the reference for resynchronising follows the log's time, not a record
            # whose (CRC-less) timestamp leaps away from its neighbours'
            ts = out_i64[k - 1, O_TIMESTAMP]
            # (the very first time, too, only once its follower confirms it)
            if (last_ts >= 0 and _plausible(ts, last_ts)) or _confirms(
                buf, p + 8 + length, n, table, ts
            ):
                last_ts = ts
            p += 8 + length
            continue
        if status == 1 and trusted:
            counters[C_BAD_CRC] += 1
            inner = _inner_record(buf, p, length, n, table, last_ts)
            p = inner if inner else p + 8 + length
            continue
        if status == 4:
            # Only reachable when final: an incomplete last record, unless a verified
            # record follows (then the length byte itself was damaged).
            q = p + 1
            found = False
            while q < n - 8:
                s2, _, _, _ = _frame(buf, q, n, table)
                if s2 == 0 and _plausible(_timestamp(buf, q), last_ts):
                    found = True
                    break
                q += 1
            if not found:
                counters[C_TRUNCATED] += 1
                counters[C_TRUNCATED_BYTES] += n - p
                p = n
                break
        counters[C_RESYNCS] += 1
        counters[C_GARBAGE_BYTES] += 1
        resync = True
        p += 1
    state[S_LAST_TS] = last_ts
    state[S_RESYNC] = 1 if resync else 0
    return p, k


def crc_table(crc_extras: dict[int, int]) -> Int16Array:
    """msgid -> CRC_EXTRA lookup, -1 for ids the dialect does not define."""
    table = np.full(max(crc_extras, default=0) + 1, -1, dtype=np.int16)
    for msgid, extra in crc_extras.items():
        table[msgid] = extra
    return table


def new_outputs(size: int) -> tuple[Int64Array, Int32Array, UInt8Array]:
    """Output arrays for a buffer of ``size`` bytes (the shortest record is 16 bytes)."""
    cap = size // 16 + 1
    return np.empty((cap, 2), np.int64), np.empty((cap, 2), np.int32), np.empty((cap, 4), np.uint8)
