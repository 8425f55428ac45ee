#!/usr/bin/env python3
"""The guidance law on the shipped formations: every follower, string stability, separation.

    nice -n 15 python scripts/bench_formation.py [--episodes 20] [--seed 0] [--estimator ekf]
        [--scenario v5 ...] [--no-feedforward] [--json]

Kinematic world, each scenario's sensor (paper noise), the relative-state EKF per follower. For
every formation: each follower's success rate, steady and post-settle range / azimuth RMS and
nearest approach; along every chain from the leader (a V has two, one per wing) the ratio of
the last follower's RMS to the first's (steady window, and post-settle: every manoeuvre after
``settle_by_s``); the least separation between any two aircraft and the collisions. Beside it,
the pair on the same leader programme (the formation's first follower's start, circle_paper's
slot: 30 m at 225 deg), and the worst follower's figures over the pair's.

``--no-feedforward`` flies the law without the followed aircraft's broadcast airspeed target
(``leader_airspeed_feedforward: 0``): what that broadcast does for the chain.
``--leader-turn-rate`` is an experiment: every follower also hears the leader's broadcast, and
its law takes the leader's turn rate (from its roll, pitch, climb, airspeed) in place of the
followed aircraft's (:class:`LeaderTurnRateEnv`).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from formation_bridge.config import read_yaml
from formation_bridge.control.baseline import Baseline, baseline_config
from formation_bridge.control.observations import observe
from formation_bridge.learning import evaluate
from formation_bridge.learning.env import EnvConfig
from formation_bridge.learning.evaluate import evaluate_controller
from formation_bridge.learning.formation_env import FormationFleetEnv
from formation_bridge.physics.relative import turn_rates_about_velocity
from formation_bridge.scenarios import LEADER_NAME, load_scenario, scenario_path
from formation_bridge.sim.kinematic import view

SCENARIOS = ("v5", "echelon4", "line_astern5", "v5_racetrack", "echelon4_racetrack", "line_astern5_racetrack")
PAIR_SLOT = {"range_m": 30, "eta_l_deg": 225, "xi_f_deg": 0}


class LeaderTurnRateEnv(FormationFleetEnv):
    """The experiment of ``--leader-turn-rate``: each follower's turn-rate input is the leader's
    (its broadcast, heard by every follower), not the followed aircraft's."""

    def _observe(self, feed=None):
        super()._observe(feed)
        leader = view(self.world.state, 0)  # (N,): each formation's leader
        omega = turn_rates_about_velocity(leader.phi_rad, leader.gamma_rad, leader.climb_mps, leader.airspeed_mps)
        self._last_inputs = self._last_inputs._replace(turn_rate_l=np.tile(omega, self.k))
        return observe(self.config.observation, self._last_inputs)


def chains(name: str) -> list[list[str]]:
    """Every path from the leader to a follower nobody follows, in flying order."""
    slots = load_scenario(name).slots()
    parent = {f.name: f.follows for f in slots}
    followed = set(parent.values())
    out = []
    for leaf in [f.name for f in slots if f.name not in followed]:
        path = [leaf]
        while parent[path[-1]] != LEADER_NAME:
            path.append(parent[path[-1]])
        out.append(path[::-1])
    return out


def pair_file(name: str, folder: Path) -> Path:
    """The pair on the formation's leader programme: its first follower's start, circle_paper's slot."""
    data = read_yaml(scenario_path(name))
    first = data.pop("followers")[0]
    data.update(name=f"{name}_pair", formation=PAIR_SLOT, follower_start=first.get("start") or data["follower_start"])
    path = folder / f"{name}_pair.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _ratio(a, b):
    return None if a is None or not b else a / b


def measure(name: str, cfg: EnvConfig, episodes: int, seed: int, folder: Path) -> dict:
    kw = dict(episodes=episodes, seed=seed, factory=True)

    def law(env):
        return Baseline.for_env(env, cfg.action.base_gains)

    entry = evaluate_controller(law, cfg, scenarios=(name,), **kw)["scenarios"][0]
    pair = evaluate_controller(law, cfg, scenarios=(str(pair_file(name, folder)),), **kw)["scenarios"][0]
    by_name = {f["name"]: f for f in entry["followers"]}
    followers = [{"name": f["name"], "success_rate": f["success_rate"], "range_rms_m": f["range_rms_m"],
                  "azimuth_rms_deg": f["azimuth_rms_deg"], "post_settle_range_rms_m": f["post_settle"]["range_rms_m"],
                  "post_settle_azimuth_rms_deg": f["post_settle"]["azimuth_rms_deg"], "in_band_pct": f["in_band_pct"],
                  "closest_approach_m": f["closest_approach_m"]} for f in entry["followers"]]
    chain_rows = []
    for chain in chains(name):
        first, last = by_name[chain[0]], by_name[chain[-1]]
        chain_rows.append({"chain": chain,
                           "steady_last_over_first": _ratio(last["range_rms_m"], first["range_rms_m"]),
                           "post_settle_last_over_first": _ratio(last["post_settle"]["range_rms_m"],
                                                                 first["post_settle"]["range_rms_m"])})
    return {"scenario": name, "episodes": episodes, "followers": followers, "chains": chain_rows,
            "closest_approach_m": entry["closest_approach_m"], "collisions": entry["collisions"],
            "guard_fraction": entry["guard_fraction"],
            "pair": {"success_rate": pair["success_rate"], "range_rms_m": pair["range_rms_m"],
                     "azimuth_rms_deg": pair["azimuth_rms_deg"],
                     "post_settle_range_rms_m": pair["post_settle"]["range_rms_m"]},
            "worst_over_pair": {"range_rms": _ratio(entry["range_rms_m"], pair["range_rms_m"]),
                                "azimuth_rms": _ratio(entry["azimuth_rms_deg"], pair["azimuth_rms_deg"]),
                                "post_settle_range_rms": _ratio(entry["post_settle"]["range_rms_m"],
                                                                pair["post_settle"]["range_rms_m"])}}


def _f(v, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def print_row(r: dict) -> None:
    err = sys.stderr
    print(f"\n{r['scenario']} ({r['episodes']} episodes): least separation {_f(r['closest_approach_m'], '.1f')} m, "
          f"{r['collisions']} collisions, guard {100 * r['guard_fraction']:.2f} % of follower-steps", file=err)
    print(f"  {'follower':<10}{'success':>8}{'range rms':>11}{'az rms':>9}{'post rng':>10}{'post az':>9}"
          f"{'in band':>9}{'nearest':>9}", file=err)
    p = r["pair"]
    rows = [*r["followers"], {"name": "(pair)", "success_rate": p["success_rate"], "range_rms_m": p["range_rms_m"],
                              "azimuth_rms_deg": p["azimuth_rms_deg"],
                              "post_settle_range_rms_m": p["post_settle_range_rms_m"]}]
    for f in rows:
        print(f"  {f['name']:<10}{f['success_rate']:>8.0%}{_f(f['range_rms_m'], '.2f'):>9} m"
              f"{_f(f['azimuth_rms_deg'], '.2f'):>7} °{_f(f['post_settle_range_rms_m'], '.2f'):>8} m"
              f"{_f(f.get('post_settle_azimuth_rms_deg'), '.2f'):>7} °{_f(f.get('in_band_pct'), '.0f'):>8}%"
              f"{_f(f.get('closest_approach_m'), '.1f'):>7} m", file=err)
    for c in r["chains"]:
        print(f"  chain {' > '.join(c['chain'])}: last/first steady {_f(c['steady_last_over_first'], '.2f')}, "
              f"post-settle {_f(c['post_settle_last_over_first'], '.2f')}", file=err)
    w = r["worst_over_pair"]
    print(f"  worst follower / pair: range {_f(w['range_rms'], '.2f')}, azimuth {_f(w['azimuth_rms'], '.2f')}, "
          f"post-settle range {_f(w['post_settle_range_rms'], '.2f')}", file=err)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scenario", nargs="+", default=list(SCENARIOS))
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--estimator", choices=["ekf", "none"], default="ekf")
    p.add_argument("--no-feedforward", action="store_true")
    p.add_argument("--leader-turn-rate", action="store_true")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    cfg = replace(baseline_config(EnvConfig()), estimator=a.estimator)
    if a.no_feedforward:
        gains = replace(cfg.action.base_gains, leader_airspeed_feedforward=0.0)
        cfg = replace(cfg, action=replace(cfg.action, base_gains=gains))
    if a.leader_turn_rate:
        evaluate.FormationFleetEnv = LeaderTurnRateEnv  # (the experiment's env for every formation)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.scenario:
            rows.append(measure(name, cfg, a.episodes, a.seed, Path(tmp)))
            print_row(rows[-1])
    if a.json:
        print(json.dumps({"estimator": a.estimator, "feedforward": not a.no_feedforward,
                          "leader_turn_rate": a.leader_turn_rate, "results": rows}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
