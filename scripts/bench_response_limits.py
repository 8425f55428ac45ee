#!/usr/bin/env python3
"""How much of the guidance law's error on manoeuvring leaders is set by the airframe's response?

    python scripts/bench_response_limits.py [--episodes 8] [--noise none] [--seed 0]
                                            [--lead 1 3] [--scenario NAME ...] [--json]

Flies the classical guidance law (`--controller baseline`) in the kinematic world with the
calibrated aerosonde response (aircraft/aerosonde/airframe.yaml) and with copies of that airframe
whose airspeed channel is made faster: a shorter lag (`airspeed_tau_s` 0.2 s instead of 2.12), a
higher slew limit (`accel_max_mps2` 20 instead of 1.15), both, and both with an instant roll as
well. Each variant is a real airframe folder in a temporary directory, loaded through
`EnvConfig(airframe=...)` like any user airframe; every variant sees the same scenarios, seeds and
initial conditions. `--lead` evaluates the law at each airspeed lead gain
(`GuidanceGains.airspeed_lead`; docs/guidance.md, "Airspeed lead") on the calibrated airframe.

Prints range / azimuth RMS per scenario and variant (steady state, simulator truth).
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

import yaml

from formation_bridge import paths
from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.learning.env import EnvConfig
from formation_bridge.learning.evaluate import evaluate_controller

SCENARIOS = ["figure8", "racetrack", "speed_steps", "random_smooth", "circle_paper"]
VARIANTS = {
    "calibrated": {},
    "airspeed lag 0.2 s": {"airspeed_tau_s": 0.2},
    "airspeed slew 20 m/s²": {"accel_max_mps2": 20.0},
    "both": {"airspeed_tau_s": 0.2, "accel_max_mps2": 20.0},
    "both + instant roll": {"airspeed_tau_s": 0.2, "accel_max_mps2": 20.0, "roll_tau_s": 0.02,
                            "roll_rate_max_deg_s": 1000.0},
}


def variant_airframe(folder: Path, response: dict) -> Path:
    """A copy of aircraft/aerosonde at ``folder`` with ``response`` fields replaced (a real airframe folder)."""
    shutil.copytree(paths.aircraft_dir() / "aerosonde", folder)
    doc = yaml.safe_load((folder / "airframe.yaml").read_text())
    doc["response"].update(response)
    (folder / "airframe.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    return folder


def evaluate(airframe: str, lead: float, args: argparse.Namespace) -> dict:
    gains = GuidanceGains(airspeed_lead=lead)
    config = baseline_config(EnvConfig(airframe=airframe))
    result = evaluate_controller(lambda env: Baseline.for_env(env, gains), config, scenarios=tuple(args.scenario),
                                 episodes=args.episodes, seed=args.seed, noise=args.noise, factory=True,
                                 estimator="ekf")
    return {s["scenario"]: (s["range_rms_m"], s["azimuth_rms_deg"]) for s in result["scenarios"]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--noise", default="none", help="sensor profile (configs/sensors.yaml); default none")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--lead", type=float, nargs="+", default=[1.0, 3.0],
                   help="airspeed lead gains to evaluate (the response variants use the first)")
    p.add_argument("--scenario", nargs="+", default=SCENARIOS)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.episodes < 1 or not all(math.isfinite(k) and k > 0 for k in args.lead):
        print("bench_response_limits: --episodes must be >= 1 and every --lead > 0", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folders = []
        for i, (name, response) in enumerate(VARIANTS.items()):
            folders.append(folder := variant_airframe(Path(tmp) / f"variant{i}", response))
            rows.append({"airframe": name, "lead": args.lead[0], "scores": evaluate(str(folder), args.lead[0], args)})
            print(f"... {name}", file=sys.stderr, flush=True)
        calibrated = str(folders[0])  # VARIANTS' first entry: no change
        for lead in args.lead[1:]:
            rows.append({"airframe": "calibrated", "lead": lead, "scores": evaluate(calibrated, lead, args)})
            print(f"... lead {lead}", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print("| airframe response | lead | " + " | ".join(args.scenario) + " |")
    print("|---|---:|" + "---|" * len(args.scenario))
    for row in rows:
        cells = [f"{row['scores'][s][0]:.2f} m / {row['scores'][s][1]:.2f}°" for s in args.scenario]
        print(f"| {row['airframe']} | {row['lead']:g} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
