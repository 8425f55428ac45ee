#!/usr/bin/env python3
"""Speed of ``formation-bridge replay`` against the flight time its log covers.

    python scripts/bench_replay.py [--log RUN/mavlink.tlog | --duration 300] [--repeat 3] [--json]

Without ``--log`` it first records one: ``formation-bridge sim`` (circle_paper, seed 0,
lockstep) for ``--duration`` simulated seconds into a temporary directory. Then it times

- ``replay()`` in-process, best of ``--repeat``: reading the tlog through pymavlink and
  re-running BridgeCore over it (the report's ``replay_wall_s``: set-up, summary and plots
  excluded), with the process CPU time of the whole call beside it (less sensitive to other
  load on the machine);
- the CLI end to end once (``formation-bridge replay LOG --json`` in a new interpreter: imports
  and set-up included).

"x real time" = the log's flight time (autopilot clock) / wall time. The target (issue #7) is
at least 50x. The machine's load average is printed with the figures: the numbers scale with it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def record(duration_s: float, out: Path) -> Path:
    from formation_bridge.commands.simulate import run_sim

    summary = run_sim(duration_s=duration_s, out=str(out), plots=False, quiet=True)
    return Path(summary["run_dir"]) / "mavlink.tlog"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--log", type=Path, help="an existing tlog (with its run directory's bridge.json/summary.json)")
    p.add_argument("--duration", type=float, default=300.0, help="simulated seconds to record (without --log)")
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", action="store_true")
    a = p.parse_args()

    from formation_bridge.companion.replay import replay

    with tempfile.TemporaryDirectory(prefix="bench_replay_") as tmp:
        log = a.log
        if log is None:
            t = time.perf_counter()
            log = record(a.duration, Path(tmp))
            sys.stderr.write(f"recorded {a.duration:g} s of sim in {time.perf_counter() - t:.1f} s: {log}\n")
        runs = []
        for _ in range(a.repeat):
            cpu, wall = time.process_time(), time.perf_counter()
            rep = replay(log)
            runs.append({"replay_wall_s": rep["replay_wall_s"], "call_wall_s": time.perf_counter() - wall,
                         "call_cpu_s": time.process_time() - cpu})
        best = min(runs, key=lambda r: r["replay_wall_s"])
        wall = time.perf_counter()
        cli = subprocess.run([sys.executable, "-m", "formation_bridge", "replay", str(log), "--json"],
                             capture_output=True, text=True, check=True)
        cli_wall_s = time.perf_counter() - wall
        cli_rep = json.loads(cli.stdout)
    flight_s = rep["duration_s"]
    result = {
        "log": str(log), "flight_s": flight_s, "packets": rep["packets"], "ticks": rep["ticks"],
        "exact": rep["exact"] and cli_rep["exact"],
        "replay_wall_s": best["replay_wall_s"], "x_real_time": flight_s / best["replay_wall_s"],
        "call_cpu_s": best["call_cpu_s"], "x_real_time_cpu": flight_s / best["call_cpu_s"],
        "cli_wall_s": cli_wall_s, "x_real_time_cli": flight_s / cli_wall_s,
        "runs": runs, "load_average": os.getloadavg(), "cpus": os.cpu_count(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(), "python": platform.python_version(),
    }
    print(f"log {result['log']}: {flight_s:.0f} s of flight, {result['packets']} packets, {result['ticks']} ticks, "
          f"exact {result['exact']}")
    print(f"replay (best of {a.repeat}): {best['replay_wall_s']:.2f} s wall = x{result['x_real_time']:.0f} real time; "
          f"whole call {best['call_cpu_s']:.2f} s CPU = x{result['x_real_time_cpu']:.0f}")
    print(f"CLI end to end (new interpreter, imports included): {cli_wall_s:.2f} s = x{result['x_real_time_cli']:.0f}")
    print(f"machine: {result['cpus']} CPUs {result['machine']}, Python {result['python']}, load average "
          + " ".join(f"{v:.2f}" for v in result["load_average"]))
    if a.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
