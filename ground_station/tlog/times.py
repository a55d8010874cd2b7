"""Judging a tlog's record times: which to believe, and what to put in place of the rest.

A record's 8-byte timestamp lies outside the MAVLink packet, so no CRC covers it: a bit
flipped there (a bad SD card, an interrupted copy) passes the splitter, and one flipped
high bit moves a record by days or centuries. The reader judges each record's time as
it judges each packet's CRC, in log order, against the last time it believed (``prev``):

- a time before 2000-01-01 or after the reading's "now" plus a day is implausible;
- a time more than ``JUMP_US`` away from ``prev`` (either way) while one of the next
  two records is within ``JUMP_US`` of ``prev`` is an outlier: the neighbours agree with
  each other and not with it. A jump the next records follow is the log's own (a paused
  logger, two logs concatenated, a clock set back) and is believed; so is any time of a
  sparse log whose records are far apart. The last record of the data has no follower
  to confirm it: a jump there is an outlier, unless the believed times before it were
  themselves that far apart (a sparse log);
- everything else is believed.

An implausible or outlying record keeps its packet and takes ``prev`` as its time (the
first records, before any believed time, take the first believed time; a log with none
at all gets time 0 throughout), and is flagged and counted ("repaired"). ``prev`` starts
as the median of the first few plausible times, so that an outlier at the very start is
judged like any other. Bounds in one place: ``JUMP_US``, ``PLAUSIBLE_FROM_US``,
``FUTURE_SLACK_US``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from numba import njit

from ground_station.tlog.framing import FLAG_TIME_REPAIRED

Int64Array = npt.NDArray[np.int64]
UInt8Array = npt.NDArray[np.uint8]

PLAUSIBLE_FROM_US = 946_684_800 * 1_000_000  # 2000-01-01T00:00:00Z
FUTURE_SLACK_US = 24 * 3600 * 1_000_000  # "now" plus a day: clocks a little ahead
JUMP_US = 10 * 1_000_000  # below it, a bit flip moves a record by under 10 s: left alone
LOOKAHEAD = 2  # records after a jump that may confirm or refute it
SEED_SAMPLES = 9

# The judge's state across chunks: 0 = the last believed time (-1 none yet), 1 = repaired
# so far, 2 = records judged so far, 3 = the gap between the last two believed times,
# 4 = whether a record's time was believed yet (before that, prev is only the seed).
S_PREV = 0
S_REPAIRED = 1
S_JUDGED = 2
S_GAP = 3
S_BELIEVED = 4
N_STATE = 5


def new_state() -> Int64Array:
    state = np.zeros(N_STATE, np.int64)
    state[S_PREV] = -1
    state[S_GAP] = -1
    return state


def seed(state: Int64Array, times_us: Int64Array, lo_us: int, hi_us: int) -> None:
    """Start ``prev`` at the median of the first plausible times (before the first chunk)."""
    if state[S_PREV] >= 0 or state[S_JUDGED] > 0:
        return
    plausible = times_us[(times_us >= lo_us) & (times_us <= hi_us)][:SEED_SAMPLES]
    if plausible.size:
        state[S_PREV] = int(np.sort(plausible)[(plausible.size - 1) // 2])


@njit(cache=True, nogil=True)
def judge(  # noqa: PLR0917 - numba kernels take positional arguments only
    times_us: Int64Array,
    ahead_us: Int64Array,
    flags: UInt8Array,
    state: Int64Array,
    lo_us: int,
    hi_us: int,
    jump_us: int,
) -> None:  # pragma: no cover - compiled; tested through the reader
    """Judge one chunk's times in place; ``ahead_us``: the raw times of the records that
    follow the chunk (up to LOOKAHEAD; empty at the end of the data)."""
    n = times_us.shape[0]
    m = ahead_us.shape[0]
    prev = state[0]
    gap = state[3]
    believed = state[4] != 0
    pending = -1  # the first record of a run before any believed time
    raw = times_us.copy()  # followers are judged on their own times, not repaired ones
    for i in range(n):
        t = raw[i]
        ok = lo_us <= t <= hi_us
        if ok and prev >= 0 and abs(t - prev) > jump_us:
            # no follower: nothing confirms the jump, unless jumps are this log's pace
            refuted = not (gap > jump_us)
            for j in range(i + 1, i + 1 + LOOKAHEAD):
                if j < n:
                    v = raw[j]
                elif j - n < m:
                    v = ahead_us[j - n]
                else:
                    break
                refuted = lo_us <= v <= hi_us and abs(v - prev) <= jump_us
                if refuted:
                    break
            ok = not refuted
        if ok:
            if pending >= 0:
                for j in range(pending, i):
                    times_us[j] = t
                pending = -1
            if believed:
                gap = abs(t - prev)
            prev = t
            believed = True
        else:
            flags[i] |= FLAG_TIME_REPAIRED
            state[1] += 1
            if believed:
                times_us[i] = prev
            elif pending < 0:
                pending = i
    if pending >= 0:  # no believed time yet: the seed's, else unknown
        for j in range(pending, n):
            times_us[j] = prev if prev >= 0 else 0
    state[0] = prev
    state[2] += n
    state[3] = gap
    state[4] = 1 if believed else 0
