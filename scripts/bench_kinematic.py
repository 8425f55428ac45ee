#!/usr/bin/env python3
"""Throughput of the batched kinematic world and of FormationVecEnv on this machine.

World-step = one control step (dt = 0.05 s) of one leader-follower pair: the leader's
guidance lookup, both autopilot lag models and both aircraft's kinematics. Env-step adds
the sensor model, the relative state, the reward and the observation.

    python scripts/bench_kinematic.py [--worlds 1024] [--seconds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from formation_bridge.learning.env import EnvConfig, FormationVecEnv
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.scenarios import ProgramTable, load_scenario, sample_program
from formation_bridge.sim.kinematic import D_, FOLLOWER, N_, V_, KinematicWorld


def bench_world(n: int, seconds: float) -> float:
    airframe = load_airframe()
    scenario = load_scenario("racetrack", airframe)
    world = KinematicWorld(airframe, n, 0.05)
    world.program = ProgramTable([sample_program(scenario, np.random.default_rng(i)) for i in range(n)])
    x = np.zeros((7, 2, n))
    x[V_], x[D_] = 20.0, -300.0
    x[N_, FOLLOWER] = -50.0
    world.set_state(np.ones(n, dtype=bool), x, np.zeros((3, n)))
    rng = np.random.default_rng(0)
    roll = rng.uniform(-0.5, 0.5, n)
    airspeed = rng.uniform(17, 25, n)
    for _ in range(50):
        world.step(roll, airspeed)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            world.step(roll, airspeed)
        steps += 100
    return steps * n / (time.perf_counter() - start)


def bench_env(n: int, seconds: float, config: EnvConfig) -> float:
    env = FormationVecEnv(config, n, seed=0)
    env.reset()
    action = np.random.default_rng(0).uniform(-1, 1, (n, env.action_size))
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(20):
            env.step(action)
        steps += 20
    return steps * n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--worlds", type=int, nargs="+", default=[1, 256, 1024, 4096])
    parser.add_argument("--seconds", type=float, default=3.0)
    args = parser.parse_args()
    results = {"machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"numpy {np.__version__}", "world_steps_per_s": {}, "env_steps_per_s": {}}
    for n in args.worlds:
        results["world_steps_per_s"][n] = round(bench_world(n, args.seconds))
        results["env_steps_per_s"][n] = round(bench_env(n, args.seconds, EnvConfig(scenarios=("random",))))
        print(f"{n:5d} worlds: {results['world_steps_per_s'][n] / 1e6:6.2f} M world-steps/s, "
              f"{results['env_steps_per_s'][n] / 1e6:6.3f} M env-steps/s", flush=True)
    print(json.dumps(results))


if __name__ == "__main__":
    main()
