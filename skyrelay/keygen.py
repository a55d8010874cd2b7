"""``skyrelay keygen FILE``: a new random MAVLink 2 signing key, hex, file mode 0600; with
``--passphrase-stdin`` the key MAVProxy and Mission Planner make of a passphrase (read from
standard input, never from the command line, which every user can see)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from skyrelay.errors import InputError, run_verb
from skyrelay.signing import key_from_passphrase, write_key

PROG = "skyrelay keygen"


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=PROG,
        description="Write a random 32-byte MAVLink 2 signing key (hex) to FILE, readable by "
        "its owner only; give it to every verb with --signing-key FILE.",
    )
    p.add_argument("file", type=Path, metavar="FILE")
    p.add_argument("--force", action="store_true", help="overwrite FILE if it exists")
    p.add_argument("--passphrase-stdin", action="store_true",
                   help="derive the key from the passphrase on standard input's first line, "
                   "as MAVProxy's 'signing setup PASSPHRASE' does (SHA-256)")  # fmt: skip
    return p


def _main(argv: list[str]) -> int:
    args = parser().parse_args(argv)
    key = None
    if args.passphrase_stdin:
        passphrase = sys.stdin.readline().rstrip("\r\n")
        if not passphrase:
            raise InputError("--passphrase-stdin: standard input holds no passphrase")
        key = key_from_passphrase(passphrase)
    try:
        write_key(args.file, force=args.force, key=key)
    except FileExistsError:
        raise InputError(f"{args.file}: exists; --force overwrites it") from None
    except IsADirectoryError:
        raise InputError(f"{args.file}: is a directory") from None
    print(f"{PROG}: wrote {args.file} (mode 0600)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv))
