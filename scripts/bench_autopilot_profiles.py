#!/usr/bin/env python3
"""The classical baseline on the kinematic world behind each shipped autopilot profile.

    python scripts/bench_autopilot_profiles.py [--scenario circle_paper] [--episodes 10] [--seed 0] [--json]

One row per follower autopilot: the airframe's own ``response`` (what the policies and the law
are tuned on), then every profile in ``configs/autopilots`` (``EnvConfig.autopilot_profile``).
Same seed, same initial conditions for every row: the differences are the autopilot's.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

from formation_bridge import paths
from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.learning.env import EnvConfig
from formation_bridge.learning.evaluate import evaluate_controller


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", default="circle_paper")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    profiles = [None, *sorted(f.stem for f in (paths.configs_dir() / "autopilots").glob("*.yaml"))]
    rows = []
    for name in profiles:
        cfg = replace(baseline_config(EnvConfig()), autopilot_profile=name)
        res = evaluate_controller(Baseline.for_env, cfg, scenarios=(a.scenario,), episodes=a.episodes, seed=a.seed,
                                  factory=True)["scenarios"][0]
        rows.append({"follower_autopilot": name or "airframe response", **{k: res[k] for k in (
            "success_rate", "range_rms_m", "azimuth_rms_deg", "elevation_rms_deg", "settling_time_s")}})
    if a.json:
        print(json.dumps(rows))
        return 0
    print(f"{'follower autopilot':<24}{'success':>8}{'range rms':>11}{'az rms':>9}{'el rms':>9}{'settle s':>10}",
          file=sys.stderr)
    for r in rows:
        def f(v, fmt):
            return "-" if v is None else format(v, fmt)
        print(f"{r['follower_autopilot']:<24}{r['success_rate']:>8.0%}{f(r['range_rms_m'], '.2f'):>9} m"
              f"{f(r['azimuth_rms_deg'], '.2f'):>7} °{f(r['elevation_rms_deg'], '.2f'):>7} °"
              f"{f(r['settling_time_s'], '.1f'):>10}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
