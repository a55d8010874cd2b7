"""``python -m planner plan MISSION [--out DIR] [--seed N]`` (the ``skyrelay plan`` verb)."""

from __future__ import annotations

import sys

from planner.cli import main as plan_main

USAGE = "usage: python -m planner plan MISSION [--out DIR] [--seed N]"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in {"-h", "--help"}:
        print(USAGE)
        return 0 if args else 2
    if args[0] != "plan":
        print(f"python -m planner: unknown verb {args[0]!r}; {USAGE}", file=sys.stderr)
        return 2
    return plan_main(args[1:])


if __name__ == "__main__":
    sys.exit(main())
