"""Benchmark the JSBSim twin: simulated seconds per wall second, leader + follower with autopilots.

Usage: python scripts/bench_jsbsim.py [--seconds 120] [--control-hz 20]

Both aircraft fly the paper's circle (20 m/s, 200 m radius) at 120 Hz physics with their
autopilots at 60 Hz, setpoints given once per control period (no policy in the loop).
"""

from __future__ import annotations

import argparse
import math
import time

from formation_bridge.physics.airframe import G_MPS2
from formation_bridge.sim.jsbsim_aircraft import InitialState
from formation_bridge.sim.twin import TwinSim


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0, help="simulated seconds per run")
    parser.add_argument("--control-hz", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    roll = math.atan(20.0**2 / (G_MPS2 * 200.0))
    best = 0.0
    for _ in range(args.repeats):
        twin = TwinSim(control_hz=args.control_hz)
        t0 = time.perf_counter()
        twin.reset(InitialState((0.0, 0.0, -300.0), 20.0, 0.0, 0.0, 0.0, 0.18),
                   InitialState((-25.0, -25.0, -300.0), 20.0, 0.0, 0.0, 0.0, 0.18))
        n = int(round(args.seconds * args.control_hz))
        for _ in range(n):
            twin.step(roll, 20.0, 0.0, roll, 20.0, None)
        wall = time.perf_counter() - t0
        if twin.ended:
            raise SystemExit(f"episode ended early: {twin.leader.aircraft.end_reason} "
                             f"{twin.follower.aircraft.end_reason}")
        best = max(best, n * twin.control_dt_s / wall)
        print(f"  {n * twin.control_dt_s:.0f} s simulated in {wall:.3f} s wall: {n * twin.control_dt_s / wall:.0f}x")
    print(f"two aircraft + autopilots, 120 Hz physics, 60 Hz autopilot, {args.control_hz:g} Hz setpoints: "
          f"{best:.0f}x real time (best of {args.repeats})")


if __name__ == "__main__":
    main()
