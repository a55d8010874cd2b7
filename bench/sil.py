"""How fast can a SIL mission run? ``skyrelay sil`` on the paper's scenario 1 at rising speedups.

    .venv/bin/python bench/sil.py [--speedups 20,30,40,60,80,100] [--flavor px4] [--repeat 1]
                                  [--direct]

``--direct`` runs the SIL without the network emulator between fleet and ground station
(``skyrelay sil --direct``), to see what the emulator costs.

For each speedup it runs the whole one-command SIL (fleet and ground station as two
processes over UDP) and counts it as passing when the mission completes (exit 0, every
link within R_C, no obstacle entered) *and* the tlog shows at least 10 Hz of setpoints
per airborne vehicle in the vehicles' own simulated time. It prints, per run, the wall
time, the mission's simulated time, the wall seconds per simulated minute, and the
setpoint stream's worst rate and longest gap; then the highest passing speedup.

The peer, measured in the same run: the offline planner (``skyrelay plan``, kinematic
UAVs, no MAVLink) on the same mission -- the cost of the planning alone -- so the ratio
says what flying it over MAVLink adds.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from ground_station.executor.tlog_check import check_tlog  # noqa: E402

MISSION = REPO_ROOT / "missions" / "paper_scenario1.toml"


def run(cmd: list[str], timeout_s: float) -> tuple[int, float, str]:
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        return -1, time.perf_counter() - t0, "timeout"
    return r.returncode, time.perf_counter() - t0, r.stdout + r.stderr


def offline(out: Path) -> tuple[float, float]:
    """Wall time of ``skyrelay plan`` and its simulated mission time."""
    code, wall, text = run([sys.executable, "-m", "ground_station.cli", "plan", str(MISSION),
                            "--out", str(out)], 600)  # fmt: skip
    if code != 0:
        raise SystemExit(f"offline plan failed ({code}): {text[-500:]}")
    report = json.loads((out / "report.json").read_text())
    return wall, float(report["totals"]["simulated_time_s"])


def sil_once(speedup: float, flavor: str, out: Path, *, direct: bool) -> dict[str, object]:
    cmd = [sys.executable, "-m", "ground_station.cli", "sil", str(MISSION), "--out", str(out),
           "--speedup", f"{speedup:g}", "--flavor", flavor,
           *(["--direct"] if direct else [])]  # fmt: skip
    timeout = 120 + 3600 / speedup
    code, wall, text = run(cmd, timeout)
    row: dict[str, object] = {"speedup": speedup, "code": code, "wall_s": wall}
    report_path = out / "report.json"
    if report_path.exists():
        report = json.loads(report_path.read_text())
        c = report["constraints"]
        row["mission_s"] = float(report["totals"]["simulated_time_s"])
        row["uavs"] = report["uav_count"]
        row["mean_link_m"] = report["totals"]["mean_link_length_m"]
        row["constraints_ok"] = bool(
            report["reached_target"]
            and c["all_links_within_range"]
            and (c["min_obstacle_clearance_m"] or 0) > 0
        )
    tlog = out / "mission.tlog"
    if tlog.exists():
        check = check_tlog(tlog)
        streams = list(check.streams.values())
        row["min_rate_hz"] = min((s.rate_hz for s in streams), default=0.0)
        row["max_gap_s"] = max((s.max_gap_s for s in streams), default=0.0)
        row["time_ratio"] = min((s.time_ratio for s in streams), default=0.0)
    row["passed"] = bool(
        code == 0 and row.get("constraints_ok") and float(row.get("min_rate_hz", 0.0)) >= 10.0
    )
    if not row["passed"]:
        lines = [ln for ln in text.splitlines() if "mission " in ln or "lost:" in ln]
        row["why"] = "; ".join(lines[-3:]) or text[-300:]
    return row


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--speedups", default="20,30,40,60,80,100")
    p.add_argument("--flavor", default="px4", choices=["px4", "ardupilot"])
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--direct", action="store_true", help="without the network emulator")
    args = p.parse_args()
    speedups = [float(s) for s in args.speedups.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp)
        plan_wall, plan_sim = offline(base / "plan")
        print(f"peer: skyrelay plan (offline, kinematic): {plan_wall:.1f} s wall for "
              f"{plan_sim:.0f} s of mission, {60 * plan_wall / plan_sim:.2f} s per simulated "
              "minute")  # fmt: skip
        print(f"{'speedup':>7} {'exit':>4} {'wall s':>7} {'mission s':>9} {'s/sim min':>9} "
              f"{'vs plan':>7} {'min Hz':>6} {'max gap s':>9} {'UAVs':>4} {'mean m':>6}"
              "  ok")  # fmt: skip
        best = None
        for speedup in speedups:
            for k in range(args.repeat):
                row = sil_once(
                    speedup, args.flavor, base / f"sil-{speedup:g}-{k}", direct=args.direct
                )
                mission_s = float(row.get("mission_s", 0.0) or 0.0)
                wall = float(row["wall_s"])  # type: ignore[arg-type]
                per_min = 60 * wall / mission_s if mission_s else float("nan")
                ratio = per_min / (60 * plan_wall / plan_sim)
                print(f"{speedup:7g} {row['code']!s:>4} {wall:7.1f} {mission_s:9.0f} "
                      f"{per_min:9.2f} {ratio:6.1f}x {float(row.get('min_rate_hz', 0)):6.1f} "
                      f"{float(row.get('max_gap_s', 0)):9.2f} {row.get('uavs', '-')!s:>4} "
                      f"{float(row.get('mean_link_m') or 0):6.1f}  "
                      f"{'yes' if row['passed'] else 'NO: ' + str(row.get('why', ''))}",
                      flush=True)  # fmt: skip
                if row["passed"] and (best is None or speedup > best):
                    best = speedup
        shown = "none" if best is None else f"{best:g}x"
        print(
            f"highest passing speedup: {shown} ({args.flavor}, repeat {args.repeat}, "
            f"{'direct' if args.direct else 'through the network emulator'})"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
