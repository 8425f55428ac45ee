#!/usr/bin/env python3
"""The MPC against the guidance law, with and without the leader's intent; its solve time.

    python scripts/bench_mpc.py [--episodes 4] [--seed 0] [--scenario NAME ...] [--sim kinematic|jsbsim]
                                [--timing-scenario figure8] [--json]

Flies ``eval --controller baseline``, ``eval --controller mpc`` (the leader broadcasts its intent
at 2 Hz) and ``eval --controller mpc --no-intent`` through the same code as ``eval``
(:func:`formation_bridge.learning.evaluate.evaluate_controller`): the scenarios' sensor (paper
noise), the EKF, the same seeds, hence the same initial conditions for the three. Prints per
scenario the range / azimuth RMS over the steady window (the last ``steady_window_s``), the
in-band share, the closest approach, the failed (collided or lost) episodes and the MPC's
fallbacks to the law. Then the per-step solve time of one world: one episode of
``--timing-scenario`` with intent, each tick's solve timed (ms median / p99; the eval's solves
are batched over its episodes and time all of them together).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np

from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.mpc import MPC
from formation_bridge.learning.env import EnvConfig
from formation_bridge.learning.evaluate import evaluate_controller, run_scenario

SCENARIOS = ["figure8", "racetrack", "spiral", "circle_paper", "speed_steps"]
CONTROLLERS = ("law", "mpc", "mpc_no_intent")


def _run(who: str, args: argparse.Namespace) -> dict:
    built: list = []

    def mpc_factory(env):
        c = MPC.for_env(env)
        built.append(c.mpc)
        return c

    intent = 2.0 if who == "mpc" else None
    config = replace(baseline_config(EnvConfig()), sim=args.sim, estimator="ekf", leader_intent_hz=intent)
    factory = Baseline.for_env if who == "law" else mpc_factory
    result = evaluate_controller(factory, config, scenarios=tuple(args.scenario), episodes=args.episodes,
                                 seed=args.seed, factory=True)
    rows = {}
    for j, entry in enumerate(result["scenarios"]):
        row = {k: entry.get(k) for k in ("range_rms_m", "azimuth_rms_deg", "in_band_pct", "closest_approach_m",
                                         "success_rate")}
        row["failed"] = entry["failures"]
        if built:
            m = built[j]
            row.update(fallbacks=m.fallbacks, world_ticks=m.world_ticks,
                       batch_solve_ms_median=float(np.median(m.solve_ms)),
                       batch_solve_ms_p99=float(np.percentile(m.solve_ms, 99)))
        rows[entry["scenario"]] = row
    return rows


def _timing(args: argparse.Namespace) -> dict:
    built: list = []

    def factory(env):
        c = MPC.for_env(env)
        built.append(c.mpc)
        return c

    config = replace(baseline_config(EnvConfig()), scenarios=(args.timing_scenario,), sim=args.sim, estimator="ekf",
                     leader_intent_hz=2.0)
    run_scenario(factory, config, 1, args.seed, factory=True)
    ms = np.array(built[0].solve_ms)
    return {"scenario": args.timing_scenario, "ticks": len(ms), "solve_ms_median": float(np.median(ms)),
            "solve_ms_p99": float(np.percentile(ms, 99)), "solve_ms_max": float(ms.max()),
            "fallbacks": built[0].fallbacks}


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--scenario", nargs="+", default=SCENARIOS)
    p.add_argument("--sim", choices=["kinematic", "jsbsim"], default="kinematic")
    p.add_argument("--timing-scenario", default="figure8")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    out = {who: _run(who, args) for who in CONTROLLERS}
    out["timing"] = _timing(args)
    print(f"{'scenario':<14}{'controller':<15}{'range rms':>10}{'az rms':>9}{'in band':>9}{'closest':>9}"
          f"{'failed':>7}{'fallbacks':>11}", file=sys.stderr)
    for name in args.scenario:
        for who in CONTROLLERS:
            r = out[who][name]
            fb = f"{r['fallbacks']}/{r['world_ticks']}" if "fallbacks" in r else "-"
            print(f"{name:<14}{who:<15}{_fmt(r['range_rms_m'], '.2f'):>8} m{_fmt(r['azimuth_rms_deg'], '.2f'):>7} d"
                  f"{_fmt(r['in_band_pct'], '.1f'):>8}%{_fmt(r['closest_approach_m'], '.1f'):>7} m{r['failed']:>7}"
                  f"{fb:>11}", file=sys.stderr)
    t = out["timing"]
    print(f"one world, {t['scenario']}, {t['ticks']} ticks: solve {t['solve_ms_median']:.2f} ms median, "
          f"{t['solve_ms_p99']:.2f} ms p99, {t['solve_ms_max']:.1f} ms max, {t['fallbacks']} fallbacks",
          file=sys.stderr)
    if args.json:
        print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
