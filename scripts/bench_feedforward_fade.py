"""The law with a chosen fade of its leader-airspeed feed-forward, over scenarios (JSBSim, EKF).

`eval`'s figures: the SPEC's steady window (the last 60 s) and the RMS errors from settle_by_s
(90 s in every shipped scenario) to the end, ``post_settle``, which also covers the manoeuvres the
steady window misses (the spiral's descending orbit). The same
episodes as ``formation-bridge eval --controller baseline --sim jsbsim --noise paper --seed 0``
with the same scenario list (each scenario's seed follows its place in the list).

    python scripts/bench_feedforward_fade.py --fade none 4 8 16 --scenario spiral speed_steps
    python scripts/bench_feedforward_fade.py --fade none 4 --scenario spiral --sigma-v 0   # airspeed noise off

``none``: a feed-forward that does not fade (a fade of 1e12 s: exp(-age / fade) is 1 to 1e-9 over
any episode).

docs/guidance.md, "Fading the feed-forward"; ~40 s per scenario and fade for 8 episodes on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import replace

from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.learning import env as env_module
from formation_bridge.learning import evaluate
from formation_bridge.learning.env import EnvConfig

NO_FADE_S = 1e12


def fade_arg(text: str) -> float:
    return NO_FADE_S if text == "none" else float(text)


def run(fade: float, scenarios: list[str], episodes: int, noise: str) -> list[str]:
    gains = GuidanceGains(leader_airspeed_feedforward_fade_s=fade)
    cfg = replace(baseline_config(EnvConfig()), sim="jsbsim", obs_source="sensor")
    result = evaluate.evaluate_controller(lambda e: Baseline.for_env(e, gains), cfg, scenarios=tuple(scenarios),
                                          episodes=episodes, seed=0, noise=noise, factory=True, estimator="ekf")
    def f(v):  # a figure no episode produced (e.g. none reached settle_by_s) is null in the JSON
        return "—" if v is None else f"{v:.3f}"

    lines = []
    for s in result["scenarios"]:
        post = s["post_settle"]
        label = "none" if fade == NO_FADE_S else f"{fade:g} s"
        lines.append(f"fade {label:>6s}  {s['scenario']:14s} steady {s['range_rms_m']:.3f} m "
                     f"{s['azimuth_rms_deg']:.3f} deg {s['elevation_rms_deg']:.3f} deg | after settle_by_s "
                     f"{f(post['range_rms_m'])} m {f(post['azimuth_rms_deg'])} deg | "
                     f"closest {s['closest_approach_m']:.1f} m")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fade", type=fade_arg, nargs="+", default=[NO_FADE_S, 4.0],
                    help="fade times (s; none: no fading)")
    ap.add_argument("--scenario", nargs="+", default=["spiral", "speed_steps"])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--noise", default="paper")
    ap.add_argument("--sigma-v", type=float, default=None, help="override the profile's airspeed noise (m/s)")
    args = ap.parse_args()
    if args.sigma_v is not None:
        profile = env_module.sensor_profile
        env_module.sensor_profile = lambda name: dataclasses.replace(profile(name), sigma_v_mps=args.sigma_v)
    for fade in args.fade:
        for line in run(fade, args.scenario, args.episodes, args.noise):
            print(line, flush=True)


if __name__ == "__main__":
    main()
