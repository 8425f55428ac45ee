#!/usr/bin/env python3
"""Speed of ``formation-bridge sim`` (lockstep) and the bridge's per-tick cost, over several runs.

    python scripts/bench_sim.py [--runs 3] [--duration 120] [--scenario circle_paper] [--seed 0]
                                [--policy DIR | --controller baseline] [--json]

Each run is ``formation-bridge sim --json --no-plots`` in a new interpreter (fc_sim and the
bridge as separate processes over loopback UDP), into a temporary directory. Printed: per run
and the median over the runs of the sim speed-up (simulated / wall time), the bridge step
(``policy_step_us``: estimate + controller + encoding of one tick) median and p90, and the
setpoint latency (the FC sends ATTITUDE -> it receives the matching SET_ATTITUDE_TARGET)
median / p90 / p99 / max. Targets (issue #6): speed-up >= 50, bridge step <= 100 µs median.
The figures depend on what else runs on the machine: the load average is printed beside them;
compare two versions in alternating runs in the same minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile


class RunFailed(Exception):
    """A ``sim`` run that did not finish (its last stderr line says why)."""


def run_once(duration_s: float, scenario: str, seed: int, out: str, who: list[str] | None = None) -> dict:
    """One ``sim`` run; ``who``: its controller options (``["--controller", "baseline"]``, ``["--policy", DIR]``;
    none: ``policies/default``)."""
    cmd = [sys.executable, "-m", "formation_bridge", "sim", "--scenario", scenario, "--duration", repr(duration_s),
           "--seed", str(seed), "--out", out, "--no-plots", "--json", *(who or [])]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise RunFailed(f"bench_sim: `{' '.join(cmd[2:])}` exited {proc.returncode}: {last}")
    s = json.loads(proc.stdout)
    lat = s.get("setpoint_latency_us") or {}
    bridge = s.get("bridge") or {}
    return {"sim_speedup": s["sim_speedup"], "step_us_median": bridge.get("step_us_median"),
            "step_us_p90": bridge.get("step_us_p90"), "latency_us": {k: lat.get(k) for k in ("median", "p90", "p99",
                                                                                               "max")},
            "lockstep_timeouts": s.get("lockstep_timeouts"), "load_average": os.getloadavg()[0]}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds per run")
    p.add_argument("--scenario", default="circle_paper")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--policy", metavar="DIR", help="the policy sim flies (default: policies/default)")
    who.add_argument("--controller", choices=["baseline"], help="fly the classical guidance law")
    a = p.parse_args()
    flags = ["--policy", a.policy] if a.policy else ["--controller", a.controller] if a.controller else []
    if a.runs < 1 or not a.duration > 0:
        print(f"bench_sim: --runs must be >= 1 and --duration > 0 (got {a.runs}, {a.duration})", file=sys.stderr)
        return 2
    runs = []
    with tempfile.TemporaryDirectory(prefix="bench_sim_") as tmp:
        for k in range(a.runs):
            try:
                r = run_once(a.duration, a.scenario, a.seed, os.path.join(tmp, str(k)), flags)
            except RunFailed as err:
                print(err, file=sys.stderr)
                return 2 if "exited 2" in str(err) else 1
            if r["step_us_median"] is None or not r["latency_us"].get("median"):
                print(f"bench_sim: run {k + 1} reported no bridge step or latency figures", file=sys.stderr)
                return 1
            runs.append(r)
            if not a.json:
                lat = r["latency_us"]
                print(f"run {k + 1}: x{r['sim_speedup']:.1f}  bridge step {r['step_us_median']:.0f} / "
                      f"{r['step_us_p90']:.0f} µs (median / p90)  latency {lat['median']:.0f} / {lat['p90']:.0f} / "
                      f"{lat['p99']:.0f} / {lat['max']:.0f} µs (median / p90 / p99 / max)  "
                      f"timeouts {r['lockstep_timeouts']}  load {r['load_average']:.2f}", flush=True)

    def med(key, sub=None):
        return statistics.median(r[key] if sub is None else r[key][sub] for r in runs)

    summary = {"runs": runs, "duration_s": a.duration, "scenario": a.scenario, "seed": a.seed,
               "median": {"sim_speedup": med("sim_speedup"), "step_us_median": med("step_us_median"),
                          "step_us_p90": med("step_us_p90"),
                          "latency_us": {k: med("latency_us", k) for k in ("median", "p90", "p99", "max")}}}
    if a.json:
        print(json.dumps(summary, indent=1))
    else:
        m = summary["median"]
        lat = m["latency_us"]
        print(f"median of {a.runs}: x{m['sim_speedup']:.1f}  bridge step {m['step_us_median']:.0f} / "
              f"{m['step_us_p90']:.0f} µs  latency {lat['median']:.0f} / {lat['p90']:.0f} / {lat['p99']:.0f} / "
              f"{lat['max']:.0f} µs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
