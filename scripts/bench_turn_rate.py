"""Turn rates banked about the velocity, or ``g tan(phi) / V``: the law and the EKF, A/B.

Variants: ``none`` (both the law and the estimator take ``g tan(phi) / V``),
``law`` (the law's ``omega_l`` about the leader's velocity only), ``ekf`` (the estimator's course
rates only), ``both`` (the default). `eval`'s figures (the SPEC's steady window: the last 60 s), the
RMS errors after 90 s, and the mean (signed) range and azimuth errors after 90 s, which show a bias
the RMS hides. The same episodes as ``formation-bridge eval --controller baseline --sim jsbsim
--noise paper --seed 0`` with the same scenario list.

    python scripts/bench_turn_rate.py --variant none both --scenario circle_paper spiral
    python scripts/bench_turn_rate.py --variant none law ekf both --obs truth   # the law alone, no sensing

docs/guidance.md, "The leader's turn rate"; ~40 s per scenario and variant for 8 episodes on one core.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np

from formation_bridge import env as env_module
from formation_bridge import evaluate
from formation_bridge.baseline import Baseline, baseline_config
from formation_bridge.env import EnvConfig
from formation_bridge.estimator import EstimatorParams
from formation_bridge.guidance import GuidanceGains

VARIANTS = {"none": (False, False), "law": (True, False), "ekf": (False, True), "both": (True, True)}
"""variant -> (the law's leader_turn_rate_about_velocity, the estimator's turn_rates_about_velocity)."""


def run(variant: str, scenarios: list[str], episodes: int, noise: str, obs: str) -> list[str]:
    law_rates, ekf_rates = VARIANTS[variant]
    traces = []
    episode_metrics, from_profile = evaluate.episode_metrics, EstimatorParams.from_profile

    def keep(t, e_r, e_eta, e_xi, *args, **kw):  # the error traces behind each episode's metrics
        traces.append((np.array(t), np.array(e_r), np.array(e_eta)))
        return episode_metrics(t, e_r, e_eta, e_xi, *args, **kw)

    class Params(EstimatorParams):  # the env builds its filters' parameters with from_profile
        @classmethod
        def from_profile(cls, profile, **overrides):
            return from_profile(profile, **{"turn_rates_about_velocity": ekf_rates, **overrides})

    evaluate.episode_metrics, env_module.EstimatorParams = keep, Params
    try:
        gains = GuidanceGains(leader_turn_rate_about_velocity=law_rates)
        cfg = replace(baseline_config(EnvConfig()), sim="jsbsim", obs_source=obs)
        result = evaluate.evaluate_controller(lambda e: Baseline.for_env(e, gains), cfg, scenarios=tuple(scenarios),
                                              episodes=episodes, seed=0, noise=noise, factory=True,
                                              estimator="ekf" if obs == "sensor" else "none")
    finally:
        evaluate.episode_metrics, env_module.EstimatorParams = episode_metrics, EstimatorParams
    lines = []
    for j, s in enumerate(result["scenarios"]):
        late = traces[j * episodes:(j + 1) * episodes]
        e_r = np.concatenate([e[1][e[0] > 90.0] for e in late])
        e_eta = np.concatenate([e[2][e[0] > 90.0] for e in late])
        lines.append(f"{variant:4s} {s['scenario']:14s} steady {s['range_rms_m']:.3f} m {s['azimuth_rms_deg']:.3f} deg "
                     f"{s['elevation_rms_deg']:.3f} deg | after 90 s RMS {math.sqrt(np.mean(e_r ** 2)):.3f} m "
                     f"{math.degrees(math.sqrt(np.mean(e_eta ** 2))):.3f} deg, mean {np.mean(e_r):+.3f} m "
                     f"{math.degrees(np.mean(e_eta)):+.3f} deg | closest {s['closest_approach_m']:.1f} m")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", nargs="+", choices=sorted(VARIANTS), default=["none", "both"])
    ap.add_argument("--scenario", nargs="+", default=["circle_paper", "spiral"])
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--noise", default="paper")
    ap.add_argument("--obs", choices=("sensor", "truth"), default="sensor",
                    help="sensor: the noisy sensor through the EKF (eval's); truth: the exact relative state")
    args = ap.parse_args()
    for variant in args.variant:
        for line in run(variant, args.scenario, args.episodes, args.noise, args.obs):
            print(line, flush=True)


if __name__ == "__main__":
    main()
