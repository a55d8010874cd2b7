"""``skyrelay report``: analyse a tlog into report.json, report.md and pictures.

    skyrelay report TLOG [--mission MISSION] [--out DIR]

Exit codes (DESIGN.md): 0 written, 2 bad input (one line on stderr), 3 cannot write.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ground_station.tlog.analysis import TlogAnalysis, analyse
from ground_station.tlog.errors import TlogError
from ground_station.tlog.flight import num, vehicle_summary
from ground_station.tlog.report_md import render
from ground_station.tlog.report_plots import (
    altitude_speed,
    chain_over_time,
    link_quality,
    track_map,
)
from planner import Mission, MissionError, json_ready, load_mission
from skyrelay.cli_args import RaisingParser
from skyrelay.errors import run_verb
from skyrelay.outputs import write_atomic
from skyrelay.run_folder import claim_out, interrupt_on_sigterm
from skyrelay.signing import Signing, read_key

if TYPE_CHECKING:
    from ground_station.tlog.chain import ChainResult

PROG = "skyrelay report"


def build_parser() -> argparse.ArgumentParser:
    p = RaisingParser(prog=PROG, description="Analyse a tlog: flights, modes, battery, GPS, link.")
    p.add_argument("tlog", type=Path)
    p.add_argument("--mission", type=Path, help="mission file: rebuild the relay chain over it")
    p.add_argument("--out", type=Path, help="output directory (default: report-<tlog name>)")
    p.add_argument(
        "--dialect", default="ardupilotmega", help="MAVLink dialect (default ardupilotmega)"
    )
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="check every frame's MAVLink 2 signature with this key; frames "
                   "not signed with it (or replayed) are counted and left out")  # fmt: skip
    p.add_argument("--log-level", default="WARNING", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    return p


def _utc(us: int | None) -> str | None:
    if us is None:
        return None
    return datetime.fromtimestamp(us / 1e6, UTC).isoformat(timespec="milliseconds")


def _stat(col: np.ndarray[Any, Any]) -> dict[str, Any]:
    return {"min": int(col.min()), "mean": num(col.mean(), 1), "max": int(col.max())}


def build_report(
    analysis: TlogAnalysis, chain: ChainResult | None, pictures: list[str]
) -> dict[str, Any]:
    """The whole report as a JSON-ready dict."""
    end_s = analysis.end_t_s
    radios = []
    for (sysid, compid), radio in sorted(analysis.radios.items()):
        a = radio.array()
        radios.append(
            {
                "sysid": sysid,
                "compid": compid,
                "samples": len(a),
                **{
                    name: _stat(a[:, i])
                    for i, name in enumerate(("rssi", "remrssi", "noise", "remnoise"), start=1)
                },
                "rxerrors_increase": int(a[-1, 5] - a[0, 5]) % 65536,
                "fixed_increase": int(a[-1, 6] - a[0, 6]) % 65536,
            }
        )
    return {
        "tlog": analysis.path,
        "tlog_name": Path(analysis.path).name,
        "size_bytes": analysis.size_bytes,
        "dialect": analysis.dialect,
        "start_utc": _utc(analysis.first_us),
        "end_utc": _utc(analysis.last_us),
        "duration_s": num(analysis.duration_s),
        "reader": analysis.stats.as_dict(),
        "messages": sum(analysis.by_type.values()),
        "messages_by_type": dict(sorted(analysis.by_type.items(), key=lambda kv: (-kv[1], kv[0]))),
        "mavlink_versions": {"1": analysis.versions[1], "2": analysis.versions[2]},
        "sources": [
            {
                "sysid": s.sysid,
                "compid": s.compid,
                "packets": s.packets,
                "lost": s.lost,
                "duplicates": s.duplicates,
                "loss_pct": num(s.loss_pct, 2),
            }
            for s in analysis.streams
        ],
        "vehicles": [vehicle_summary(v, end_s) for _, v in sorted(analysis.vehicles.items())],
        "radios": radios,
        "statustext": analysis.statustext,
        **({} if analysis.signing is None else {"signing": analysis.signing}),
        "refused_when_recorded": analysis.refused,
        "chain": chain.section if chain is not None else None,
        "pictures": pictures,
        "definitions": {
            "t_s": "seconds since the log's first record",
            "flight_time_s": "airborne (landed state, else armed and > 1 m above home)",
            "distance_m": "horizontal path while armed, dropouts > 5 s and > 100 m/s left out",
            "lost": "sequence-number gaps per sysid/compid; duplicates counted apart",
        },
    }


def _write(out: Path, analysis: TlogAnalysis, mission: Mission | None) -> dict[str, Any]:
    chain = None
    if mission is not None:
        # only with --mission: the chain pulls in the link model and the MQTT payloads
        from ground_station.tlog.chain import rebuild_chain  # noqa: PLC0415

        chain = rebuild_chain(mission, analysis.vehicles, end_s=analysis.end_t_s)
    pictures = ["track_map.png", "altitude_speed.png", "link_quality.png"]
    track_map(analysis, out / pictures[0], mission, chain)
    altitude_speed(analysis, out / pictures[1])
    link_quality(analysis, out / pictures[2], sorted(analysis.vehicles))
    if chain is not None and chain.section.get("rebuilt"):
        pictures.append("chain.png")
        chain_over_time(chain, out / "chain.png")
    report = build_report(analysis, chain, pictures)
    text = json.dumps(json_ready(report), indent=1, allow_nan=False)
    write_atomic(out / "report.md", render(report))
    write_atomic(out / "report.json", text + "\n")  # last: its presence says the rest is there
    return report


def main(argv: list[str] | None = None) -> int:
    return run_verb(PROG, lambda: _main(sys.argv[1:] if argv is None else argv))


def _main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=args.log_level, format=f"{PROG}: %(levelname)s %(message)s")
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    tlog: Path = args.tlog
    if not tlog.is_file():
        print(
            f"{PROG}: {tlog}: {'no such file' if not tlog.exists() else 'not a file'}",
            file=sys.stderr,
        )
        return 2
    mission = None
    if args.mission is not None:
        try:
            mission = load_mission(args.mission)
        except MissionError as exc:
            print(f"{PROG}: {exc}", file=sys.stderr)
            return 2
    signing = None
    if args.signing_key is not None:  # the tlog's own times, not a clock: nothing is signed
        signing = Signing(read_key(args.signing_key), unix_clock=lambda: 0.0)
    try:
        with interrupt_on_sigterm():
            analysis = analyse(tlog, dialect=args.dialect, signing=signing)
    except TlogError as exc:
        print(f"{PROG}: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 1
    out: Path = args.out or Path(f"report-{tlog.stem}")
    if out.exists() and not out.is_dir():
        print(f"{PROG}: --out: {out} exists and is not a folder", file=sys.stderr)
        return 2
    folder = claim_out(out, "report", PROG, keep=(tlog,))
    try:
        with interrupt_on_sigterm():
            report = _write(out, analysis, mission)
    except KeyboardInterrupt:
        folder.mark_interrupted("interrupted (SIGINT/SIGTERM) while writing the report",
                                tlog=str(tlog))  # fmt: skip
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"{PROG}: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 3
    finally:
        folder.release()
    st = analysis.stats
    print(
        f"{tlog.name}: {report['messages']} messages of {len(report['messages_by_type'])} types "
        f"over {report['duration_s']} s, {len(report['vehicles'])} vehicle(s); skipped "
        f"{st.bad_crc} bad CRC, {st.garbage_bytes} garbage bytes, {st.truncated} truncated; "
        f"repaired {st.repaired_times} record times"
    )
    if analysis.refused:
        print(f"refused by the ground station (marked in {tlog.name}.refused): "
              f"{analysis.refused} frames, left out of the series")  # fmt: skip
    if analysis.signing is not None:
        sig = analysis.signing
        bad = sig["unsigned"] + sig["bad_signature"] + sig["replay"]
        print(f"signing: {sig['accepted']} frames signed with the key, {bad} bad "
              f"({sig['unsigned']} unsigned, {sig['bad_signature']} bad signature, "
              f"{sig['replay']} replayed)")  # fmt: skip
    for v in report["vehicles"]:
        print(
            f"  sysid {v['sysid']} {v['vehicle_type']}: flight {v['flight_time_s']} s, "
            f"distance {v['distance_m']} m, max alt {v['max_alt_rel_m']} m, "
            f"modes {' > '.join(m['mode'] for m in v['modes'][:8])}"
        )
    if report["chain"] and report["chain"].get("rebuilt"):
        c = report["chain"]
        print(
            f"  chain: {c['uav_count']} UAVs, mean link {c['totals']['mean_link_length_m']} m "
            f"(last excluded), complete {c['complete']} after "
            f"{c['totals']['deployment_time_s']} s, broken {len(c['broken'])} time(s), "
            f"reaches target {c['reaches_target']}; times x{c['clock_ratio']:g} (vehicle clock)"
        )
    print(
        f"wrote {out / 'report.json'}, {out / 'report.md'} and {len(report['pictures'])} pictures"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
