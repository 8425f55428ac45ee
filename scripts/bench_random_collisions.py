"""Collisions of the guidance law in random leader manoeuvres, 6-DOF, with and without turning to clear.

The `random` worlds the default preset trains on (formation_bridge.scenarios.random_scenario:
turns down to 1.3x the tightest radius either way, reversals, airspeed steps and climbs at once),
flown in JSBSim by the law alone (the residual env with a zero correction: exactly the base law),
under the preset's EKF-level sensing, from each scenario's own starts. Per seed: collisions (the
env's 3 m), the closest approach, and the pooled steady-state RMS errors, for
``clear_by_turning`` on (the default) and off (the side-step). The worlds
are the same for both (the env draws them from the seed before the first action).

    python scripts/bench_random_collisions.py                      # seeds 100-102: 32 + 64 + 64 worlds
    python scripts/bench_random_collisions.py --seeds 7 --worlds 16
    python scripts/bench_random_collisions.py --variant on --set opening_passes_either_side=false

``--set GAIN=VALUE`` (repeatable) changes one of the law's gains (GuidanceGains) for every variant.

~4 min per 64 worlds per variant on one core of the 2-core CI machine (docs/guidance.md, "Turning to clear").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from dataclasses import replace

import numpy as np
import yaml

from formation_bridge.evaluate import run_scenario
from formation_bridge.guidance import GuidanceGains
from formation_bridge.learn import load_preset


def fly(seed: int, worlds: int, clear_by_turning: bool, settings: dict | None = None) -> dict:
    preset = load_preset("default", overrides={"env": {"sim": "jsbsim"}})
    cfg = replace(preset.env, scenarios=("random",), start_range_m=None)
    gains = replace(cfg.action.base_gains, clear_by_turning=clear_by_turning, **(settings or {}))
    cfg = replace(cfg, action=replace(cfg.action, base_gains=gains))
    metrics, _, _ = run_scenario(lambda obs: np.zeros((len(obs), 2)), cfg, worlds, seed, cfg.episode_steps)
    held = [m for m in metrics if not m.failed]
    return {"seed": seed, "worlds": worlds, "clear_by_turning": clear_by_turning, **(settings or {}),
            "collisions": sum(m.failed for m in metrics),
            "closest_m": round(min(m.closest_approach_m for m in metrics), 2),
            "range_rms_m": round(float(np.sqrt(np.mean([m.range_rms_m ** 2 for m in held]))), 3),
            "azimuth_rms_deg": round(float(np.sqrt(np.mean([m.azimuth_rms_deg ** 2 for m in held]))), 3)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[100, 101, 102])
    ap.add_argument("--worlds", type=int, nargs="+", default=[32, 64, 64], help="per seed (one value: for all)")
    ap.add_argument("--variant", choices=["both", "on", "off"], default="both")
    ap.add_argument("--set", action="append", default=[], metavar="GAIN=VALUE",
                    help="one of the law's gains for every variant (repeatable)")
    args = ap.parse_args()
    settings = {}
    for item in args.set:
        key, _, value = item.partition("=")
        if key not in {f.name for f in dataclasses.fields(GuidanceGains)} or not value:
            ap.error(f"--set {item}: expected GAIN=VALUE with GAIN one of GuidanceGains' fields")
        settings[key] = yaml.safe_load(value)
    try:
        GuidanceGains(**settings)  # a bad value: one line now, not a traceback after the first world
    except (TypeError, ValueError) as e:
        ap.error(f"--set: {e}")
    worlds = args.worlds * len(args.seeds) if len(args.worlds) == 1 else args.worlds
    if len(worlds) != len(args.seeds):
        ap.error("--worlds: one value, or one per seed")
    flags = {"both": (True, False), "on": (True,), "off": (False,)}[args.variant]
    for seed, n in zip(args.seeds, worlds, strict=True):
        for flag in flags:
            print(json.dumps(fly(seed, n, flag, settings)), flush=True)


if __name__ == "__main__":
    main()
