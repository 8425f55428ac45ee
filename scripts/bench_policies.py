"""Compare controllers on the same scenarios and seeds: ours (policies/default), the paper
reproduction (policies/paper) and the classical baseline, through `formation-bridge eval`.

    python scripts/bench_policies.py [--sim kinematic|jsbsim] [--noise paper] [--episodes 8]
                                     [--scenario NAME ...] [--out FILE.json]

Prints a markdown table (one row per controller and scenario) and the ratios ours / baseline
and ours / paper of the pooled metrics (< 1: ours is better). Runs the real CLI, so the
figures are exactly what a user gets from `eval`.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ["circle_paper", "figure8", "racetrack", "speed_steps", "spiral", "circle_stacked", "random_smooth"]
METRICS = [("success_rate", "success", "{:.0%}"), ("range_rms_m", "range RMS m", "{:.2f}"),
           ("azimuth_rms_deg", "az RMS °", "{:.2f}"), ("elevation_rms_deg", "el RMS °", "{:.2f}"),
           ("settling_time_s", "settle s", "{:.1f}"), ("overshoot_pct", "overshoot %", "{:.1f}")]


def run_eval(who: list[str], args: argparse.Namespace) -> dict:
    cmd = [sys.executable, "-m", "formation_bridge", "eval", *who, "--sim", args.sim, "--episodes",
           str(args.episodes), "--seed", str(args.seed), "--scenario", *args.scenario, "--json"]
    if args.noise:
        cmd += ["--noise", args.noise]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"bench_policies: {' '.join(who)}: {proc.stderr.strip().splitlines()[-1]}")
    return json.loads(proc.stdout)


def fmt(value, pattern: str) -> str:
    return "—" if value is None else pattern.format(value)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sim", default="kinematic", choices=["kinematic", "jsbsim"])
    p.add_argument("--noise", default=None)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", nargs="+", default=SCENARIOS)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    controllers = {"ours (policies/default)": ["--policy", str(ROOT / "policies/default")],
                   "paper (policies/paper)": ["--policy", str(ROOT / "policies/paper")],
                   "baseline": ["--controller", "baseline"]}
    results = {}
    for name, who in controllers.items():
        if who[0] == "--policy" and not Path(who[1]).is_dir():
            print(f"skipping {name}: no policy directory", file=sys.stderr)
            continue
        results[name] = run_eval(who, args)
    print(f"sim {args.sim}, noise {args.noise or 'scenario default'}, {args.episodes} episodes per scenario, "
          f"seed {args.seed}\n")
    print("| controller | scenario | " + " | ".join(label for _, label, _ in METRICS) + " |")
    print("|---|---|" + "---|" * len(METRICS))
    for name, res in results.items():
        for e in [*res["scenarios"], {**res["overall"], "scenario": "**all**"}]:
            print(f"| {name} | {e['scenario']} | " + " | ".join(fmt(e.get(k), f) for k, _, f in METRICS) + " |")
    ours = results.get("ours (policies/default)")
    if ours:
        print()
        for other in ("baseline", "paper (policies/paper)"):
            if other not in results:
                continue
            ratios = []
            for key, label, _ in METRICS[1:]:
                a, b = ours["overall"].get(key), results[other]["overall"].get(key)
                ratios.append(f"{label} {a / b:.2f}" if a is not None and b not in (None, 0) else f"{label} —")
            print(f"ours / {other}: " + ", ".join(ratios))
    if args.out:
        args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
