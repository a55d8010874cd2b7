"""The tlog package's one exception root.

Content problems in a log (bad CRC, garbage, truncation) are never raised: they are
counted in :class:`~ground_station.tlog.reader.TlogStats`. TlogError is for the caller's
mistakes and for files that cannot be opened at all.
"""

from __future__ import annotations

from skyrelay.errors import InputError


class TlogError(InputError):
    """A tlog could not be read or written as asked; the message says what and where."""
