"""The one path from an error to an exit code, for every verb (DESIGN.md: 0 ok, 1 mission
failed, 2 bad input, 3 runtime fault).

An error says which kind it is by its class: a subclass of :class:`InputError` (a mission
file, a command-line value, a log that holds no MAVLink) or of :class:`RuntimeFaultError` (a
port that cannot be bound, a broker gone, a folder that cannot be written). Each verb's
``main`` runs its body through :func:`run_verb`, which prints the one line, prefixed
``skyrelay VERB:``, and returns the code; an OSError that escapes a verb is a runtime
fault, named by its file. No traceback reaches the user for any of them.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

BAD_INPUT = 2
RUNTIME_FAULT = 3


class InputError(Exception):
    """Exit 2: the user's input is wrong; the message names the value and where."""


class RuntimeFaultError(Exception):
    """Exit 3: the input was fine, the world was not (ports, broker, disk, a peer)."""


def run_verb(prog: str, body: Callable[[], int], *, interrupted: int = 1) -> int:
    """``body()``'s exit code; an error of a known kind becomes its one line and code.
    ``interrupted``: the code for Ctrl-C (0 for servers that run until stopped)."""
    try:
        return body()
    except SystemExit as exc:  # argparse's --help, or a verb that exits on purpose
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except InputError as exc:
        _say(prog, str(exc))
        return BAD_INPUT
    except RuntimeFaultError as exc:
        _say(prog, str(exc))
        return RUNTIME_FAULT
    except KeyboardInterrupt:
        if interrupted:
            _say(prog, "interrupted")
        return interrupted
    except OSError as exc:
        _say(prog, describe_os_error(exc))
        return RUNTIME_FAULT


def describe_os_error(exc: OSError) -> str:
    """``FILE: reason`` (or the reason alone) for an OSError, without Python's noise."""
    reason = exc.strerror or str(exc)
    return f"{exc.filename}: {reason}" if exc.filename else reason


def _say(prog: str, line: str) -> None:
    print(f"{prog}: {line}", file=sys.stderr)
