#!/usr/bin/env python3
"""The formation against a real ArduPlane: SITL's ``plane`` through ``sim --follower-endpoint``.

    python scripts/bench_sitl.py [--arduplane PATH] [--scenario circle_paper ...] [--seeds 10]
                                 [--controller policy baseline mpc] [--policy DIR] [--duration 240]
                                 [--jobs 2] [--json FILE]

For every scenario, controller and seed it starts a fresh SITL (``--model plane --speedup 1 -w``
with the ``plane.parm`` beside the binary, its own ``-I`` instance and scratch directory), flies
``formation-bridge sim --scenario S --follower-endpoint tcp:... --seed N`` from the runway
(takeoff, GUIDED, the scenario, the hand-back to LOITER), stops SITL and keeps the flight's JSON.
Then one table: success, steady-window RMS, settling time, refused speed changes, the achieved
control rate and the least range to the leader, pooled over the seeds (RMS pooled by mean
squares, settling the median, refusals summed, rate and range the worst). Realtime: about
5 min a flight of 240 s. The binary: ``--arduplane``, ``$FORMATION_BRIDGE_ARDUPLANE`` or
``../shared/sitl/arduplane`` beside the repository (docs/arduplane.md says how to build one).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # run from a checkout without installing

from formation_bridge.testing import sitl  # noqa: E402


def fly(binary: Path, scenario: str, controller: str, seed: int, duration_s: float, out: Path,
        policy: Path | None = None) -> dict:
    """One flight against a fresh SITL; the ``sim --json`` object plus the exit code."""
    with tempfile.TemporaryDirectory(prefix="sitl-") as scratch, \
            sitl.run_sitl(binary, sitl.free_instance(60 + 8 * (seed % 5), 100), Path(scratch)) as endpoint:
        # (flights started together look from different instances: a port is free until SITL binds it)
        cmd = [sys.executable, "-m", "formation_bridge", "sim", "--scenario", scenario, "--follower-endpoint",
               endpoint, "--duration", repr(duration_s), "--seed", str(seed), "--json", "--no-plots", "--out", str(out)]
        if controller in ("baseline", "mpc"):
            cmd += ["--controller", controller]
        elif policy is not None:
            cmd += ["--policy", str(policy)]
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=duration_s + 600,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        summary = json.loads(proc.stdout)
    except json.JSONDecodeError:
        summary = {"error": proc.stderr.strip().splitlines()[-1:] or ["no output"]}
    summary["exit_code"] = proc.returncode
    return summary


def pool(flights: list[dict]) -> dict:
    """One row of the table from the flights of one scenario and controller."""
    ok = [f for f in flights if "scenarios" in f]
    entries = [f["scenarios"][0] for f in ok]

    def rms(key: str) -> float | None:
        vals = [e[key] for e in entries if e.get(key) is not None]
        return math.sqrt(sum(v * v for v in vals) / len(vals)) if vals else None

    settle = sorted(e["settling_time_s"] for e in entries if e.get("settling_time_s") is not None)
    rates = [f.get("control_rate_hz") for f in ok if f.get("control_rate_hz") is not None]
    closest = [e["closest_approach_m"] for e in entries if e.get("closest_approach_m") is not None]
    return {
        "flights": len(flights), "flown": len(ok),
        "success": sum(e["success_rate"] for e in entries),
        "in_band_pct": (sum(e["in_band_pct"] for e in entries if e.get("in_band_pct") is not None)
                        / max(1, sum(e.get("in_band_pct") is not None for e in entries))),
        "range_rms_m": rms("range_rms_m"), "azimuth_rms_deg": rms("azimuth_rms_deg"),
        "elevation_rms_deg": rms("elevation_rms_deg"),
        "settling_time_s": settle[len(settle) // 2] if settle else None,
        "refused": sum((f.get("bridge") or {}).get("denied", 0) + (f.get("bridge") or {}).get("failed_holds", 0)
                       for f in ok),
        "control_rate_hz_min": min(rates) if rates else None, "closest_m": min(closest) if closest else None,
        "exit_codes": sorted({f["exit_code"] for f in flights}),
    }


def table(rows: dict) -> str:
    def f(v, fmt):
        return "-" if v is None else format(v, fmt)

    lines = ["| scenario | controller | success | in band | range RMS | azimuth RMS | elevation RMS | "
             "settle (median) | refused | rate (least) | closest |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (scenario, controller), r in rows.items():
        lines.append(f"| {scenario} | {controller} | {r['success']:.0f}/{r['flights']} | {r['in_band_pct']:.0f} % "
                     f"| {f(r['range_rms_m'], '.2f')} m "
                     f"| {f(r['azimuth_rms_deg'], '.2f')}° | {f(r['elevation_rms_deg'], '.2f')}° | "
                     f"{f(r['settling_time_s'], '.1f')} s | {r['refused']} | {f(r['control_rate_hz_min'], '.2f')} Hz "
                     f"| {f(r['closest_m'], '.1f')} m |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arduplane", type=Path, default=sitl.arduplane_binary(),
                   help="the SITL binary (plane.parm beside it)")
    p.add_argument("--scenario", nargs="+", default=["circle_paper"])
    p.add_argument("--controller", nargs="+", choices=["policy", "baseline", "mpc"], default=["policy", "baseline"],
                   help="policy: --policy (default policies/default); baseline: the law; mpc: the MPC")
    p.add_argument("--policy", type=Path, help="the policy directory the 'policy' controller flies")
    p.add_argument("--seeds", type=int, default=10, help="seeds 0..N-1 (default: 10)")
    p.add_argument("--duration", type=float, default=240.0, help="simulated seconds of formation (default: 240)")
    p.add_argument("--jobs", type=int, default=1,
                   help="flights at once, each its own SITL (default 1; 2 on two cores keeps realtime)")
    p.add_argument("--json", type=Path, help="write every flight's JSON and the table's rows here")
    args = p.parse_args(argv)
    if not sitl.usable(args.arduplane):
        sys.stderr.write(f"bench_sitl: no ArduPlane SITL binary with plane.parm beside it at {args.arduplane}\n")
        return 2
    if args.seeds < 1 or args.jobs < 1 or not math.isfinite(args.duration) or args.duration <= 0:
        sys.stderr.write("bench_sitl: --seeds and --jobs must be >= 1 and --duration > 0\n")
        return 2
    rows, flights = {}, {}
    with tempfile.TemporaryDirectory(prefix="bench-sitl-") as out:
        try:
            for scenario in args.scenario:
                for controller in args.controller:
                    with ThreadPoolExecutor(args.jobs) as pool_:  # (each flight is its own processes)
                        futures = [pool_.submit(fly, args.arduplane, scenario, controller, seed, args.duration,
                                                Path(out), args.policy) for seed in range(args.seeds)]
                        done = []
                        for seed, future in enumerate(futures):
                            r = future.result()
                            e = (r.get("scenarios") or [{}])[0]
                            sys.stderr.write(f"{scenario} {controller} seed {seed}: exit {r['exit_code']}, success "
                                             f"{e.get('success_rate')}, range rms {e.get('range_rms_m')}\n")
                            done.append(r)
                    flights[f"{scenario}/{controller}"] = done
                    rows[(scenario, controller)] = pool(done)
        except KeyboardInterrupt:
            sys.stderr.write("bench_sitl: interrupted; the table holds the finished rows\n")
            print(table(rows))
            return 130
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps({"rows": {f"{s}/{c}": r for (s, c), r in rows.items()}, "flights": flights},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
