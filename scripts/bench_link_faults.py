#!/usr/bin/env python3
"""The formation through a bad link: drop, delay, duplicate, reorder, blackout, bridge restart (issue #8).

    python scripts/bench_link_faults.py [--duration 30] [--seed 0] [--only NAME[,NAME]] [--json]

Every case is one flight of the real processes with the simulated FC on the **realtime** clock
(in lockstep the FC would wait for the bridge whatever the latency, and a lost packet would cost
only wall time): ``python -m formation_bridge.sim.flight_controller --realtime`` and ``python -m
formation_bridge.companion.bridge`` (the classical baseline), with :class:`formation_bridge.testing.netfault.FaultyLink`
between the bridge and all three of the FC's ports. Faults are per datagram and the same in
both directions unless a case says otherwise. The scenario is circle_paper's leader and
set-point with the follower starting 6 m off it (it settles in about 10 s).

Reported per case, on the simulator's truth (``truth.csv``): the formation errors (RMS and max
|e|) over the last ``--window`` seconds and whether every sample is inside the SPEC band
(|e_r| <= 2 m, |e_eta| <= 3 deg, |e_xi| <= 3 deg); the share of steps the FC flew a forced (the
bridge's) roll; and for the outage cases the time from the outage's start to the FC's failsafe
(its 3 s GUIDED override timeout: the roll goes back to the loiter controller), and from its end
to the first forced roll again (the bridge commanding) and back into the band.

``tests/test_link_faults.py`` runs :func:`fly` on two short cases.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402

from formation_bridge.commands.simulate import read_json_line, read_truth, truth_window  # noqa: E402
from formation_bridge.companion import codec as mc  # noqa: E402
from formation_bridge.metrics import in_band  # noqa: E402
from formation_bridge.testing import netfault as nf  # noqa: E402
from formation_bridge.testing.netfault import BLACKOUT, LinkFaults  # noqa: E402

CLEAN = LinkFaults()


@dataclass(frozen=True)
class Phase:
    """From sim time ``t_s`` on, these faults (up: bridge -> FC, down: FC -> bridge)."""

    t_s: float
    up: LinkFaults
    down: LinkFaults


@dataclass
class Flight:
    """What one flight left: the truth, the bridges' summaries, the proxy's counts, the timeline."""

    workdir: Path
    truth: dict
    fc_done: dict
    bridges: list[dict]
    proxy: dict
    phases_at_s: list[float]
    """Sim time at which each phase took effect (the first downlink ATTITUDE at or after its t_s)."""
    setpoints_sent_s: list[float] = field(default_factory=list)
    """FC time when each SET_ATTITUDE_TARGET of the bridge reached the proxy (before the faults)."""
    kill_at_s: float | None = None
    restart_at_s: float | None = None
    wall_s: float = 0.0


class _Tap:
    """The proxy's tap (its thread): the FC clock off the follower ATTITUDE, the phase changes at
    their sim times (exact: the datagram that reaches the time is the first to meet the new
    faults), and when the bridge's setpoints went out."""

    def __init__(self, phases: list[Phase]) -> None:
        self.rx = {nf.UP: mc.new_mav(255, 0), nf.DOWN: mc.new_mav(255, 0)}
        self.t_s = 0.0
        self.phases = sorted(phases, key=lambda p: p.t_s)
        self.applied: list[float] = []
        self.setpoints: list[float] = []
        self.link: nf.FaultyLink | None = None

    def __call__(self, name: str, direction: str, data: bytes) -> None:
        if name != "follower":
            return
        for m in mc.parse_datagram(self.rx[direction], data):
            kind = m.get_type()
            if direction == nf.DOWN and kind == "ATTITUDE" and m.get_srcSystem() == 1:
                self.t_s = max(self.t_s, m.time_boot_ms / 1000.0)
                while len(self.applied) < len(self.phases) and self.t_s >= self.phases[len(self.applied)].t_s:
                    p = self.phases[len(self.applied)]
                    self.link.set_faults(up=p.up, down=p.down)
                    self.applied.append(self.t_s)
            elif direction == nf.UP and kind == "SET_ATTITUDE_TARGET":
                self.setpoints.append(self.t_s)



def _bridge(link: nf.FaultyLink, scenario: Path, duration_s: float, log: Path, env: dict) -> subprocess.Popen:
    url = "udpout:127.0.0.1:{}".format
    return subprocess.Popen(
        [sys.executable, "-m", "formation_bridge.companion.bridge", "--connect", url(link.ports["follower"]),
         "--leader",
         url(link.ports["leader"]), "--sensor", url(link.ports["sensor"]), "--scenario", str(scenario), "--until",
         repr(duration_s), "--idle-timeout", "30", "--log", str(log)],
        stdout=subprocess.PIPE, stderr=open(log.with_suffix(".log"), "w"), text=True, env=env)


def fly(workdir: Path, duration_s: float, phases: list[Phase] | None = None, seed: int = 0,
        kill_bridge_s: float | None = None, restart_bridge_s: float | None = None) -> Flight:
    """One realtime flight through a :class:`~formation_bridge.testing.netfault.FaultyLink` whose faults
    follow ``phases`` (by the FC's clock; none: a clean link). ``kill_bridge_s``: SIGKILL the
    bridge at that FC time; ``restart_bridge_s``: start a new one then (nobody tells it anything)."""
    workdir.mkdir(parents=True, exist_ok=True)
    scenario = workdir / "near_circle.yaml"
    nf.write_near_scenario(scenario, duration_s)
    env = {**os.environ, "MAVLINK20": "1", "PYTHONWARNINGS": "ignore"}
    tap = _Tap(phases or [])
    wall0 = time.perf_counter()
    fc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--realtime",
                           "--scenario", str(scenario),
                           "--seed", str(seed), "--duration", repr(duration_s), "--truth-log",
                           str(workdir / "truth.csv"), "--start-timeout", "60"],
                          stdout=subprocess.PIPE, stderr=open(workdir / "fc_sim.log", "w"), text=True, env=env)
    bridges: list[subprocess.Popen] = []
    outputs: list[dict] = []
    done = None
    kill_at = restart_at = None
    try:
        ready = read_json_line(fc, 60.0)
        assert ready and ready.get("event") == "ready", ready
        with nf.FaultyLink(ready["ports"], seed=seed, tap=tap) as link:
            tap.link = link
            bridges.append(_bridge(link, scenario, duration_s, workdir / "bridge1", env))
            deadline = time.perf_counter() + duration_s + 90.0
            while done is None:
                if time.perf_counter() > deadline:
                    raise TimeoutError("the simulated FC did not finish")
                try:
                    line = read_json_line(fc, 0.01)
                except EOFError:
                    raise RuntimeError(f"the simulated FC exited with {fc.wait(5)}") from None
                if line and line.get("event") == "done":
                    done = line
                if kill_bridge_s is not None and kill_at is None and tap.t_s >= kill_bridge_s:
                    bridges[-1].send_signal(signal.SIGKILL)
                    kill_at = tap.t_s
                if (restart_bridge_s is not None and restart_at is None and kill_at is not None
                        and tap.t_s >= restart_bridge_s):
                    bridges.append(_bridge(link, scenario, duration_s, workdir / "bridge2", env))
                    restart_at = tap.t_s
            for b in bridges:
                try:  # a bridge that saw the last tick has ended by itself; else (the FC ended early) SIGTERM
                    out, _ = b.communicate(timeout=3)
                except subprocess.TimeoutExpired:
                    b.terminate()
                    out, _ = b.communicate(timeout=30)
                lines = (out or "").strip().splitlines()
                outputs.append({"exit": b.returncode, **(json.loads(lines[-1]) if lines else {})})
            proxy = link.stats.as_dict()
            fc.wait(30)  # it has said "done" and is exiting: let it rather than kill it
    finally:
        for proc in (fc, *bridges):
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    return Flight(workdir, read_truth(workdir / "truth.csv"), done, outputs, proxy, tap.applied, tap.setpoints,
                  kill_at, restart_at, time.perf_counter() - wall0)


# -- what a flight says ---------------------------------------------------------------------------------------


def closest(truth: dict, t0_s: float) -> float:
    """The closest the follower came to the leader (truth, m) at or after FC time t0."""
    return float(np.min(truth["r_m"][truth["t_s"] >= t0_s]))


def first_time(truth: dict, t0_s: float, condition) -> float | None:
    """The first FC time >= t0_s at which ``condition(truth, index)`` holds."""
    for i in np.nonzero(truth["t_s"] >= t0_s)[0]:
        if condition(truth, i):
            return float(truth["t_s"][i])
    return None


def failsafe_after(truth: dict, t0_s: float) -> float | None:
    """When the FC stopped flying a forced roll (its override timeout: back to its own loiter), after t0."""
    return first_time(truth, t0_s, lambda tr, i: tr["roll_forced"][i] == 0)


def commanded_after(truth: dict, t0_s: float) -> float | None:
    """When the FC flew a forced roll again (the bridge commanding) after t0."""
    return first_time(truth, t0_s, lambda tr, i: tr["roll_forced"][i] == 1)


def in_band_after(truth: dict, t0_s: float) -> float | None:
    """When the formation was back inside the SPEC band to stay (until the end of the flight)."""
    t = truth["t_s"]
    ok = in_band(truth["e_r_m"], np.radians(truth["e_eta_deg"]), np.radians(truth["e_xi_deg"]))
    bad = np.nonzero((t >= t0_s) & ~ok)[0]
    if not ok[-1]:
        return None
    return float(t[bad[-1] + 1]) if len(bad) else t0_s


# -- the cases --------------------------------------------------------------------------------------------------


def both(f: LinkFaults) -> list[Phase]:
    return [Phase(0.0, f, f)]


def outage(start_s: float, length_s: float, up: bool = True, down: bool = True) -> list[Phase]:
    return [Phase(start_s, BLACKOUT if up else CLEAN, BLACKOUT if down else CLEAN),
            Phase(start_s + length_s, CLEAN, CLEAN)]


MODERATE = LinkFaults(drop=0.15, delay_s=0.02, jitter_s=0.03, duplicate=0.05, reorder=0.05)
"""15 % loss, 20-50 ms latency, 5 % duplicates, 5 % held back 60 ms (overtaken)."""
HARSH = LinkFaults(drop=0.3, delay_s=0.05, jitter_s=0.05, duplicate=0.1, reorder=0.1)

RATE_CASES: dict[str, LinkFaults] = {
    "clean": CLEAN,
    "drop 10%": LinkFaults(drop=0.10),
    "drop 20%": LinkFaults(drop=0.20),
    "drop 30%": LinkFaults(drop=0.30),
    "drop 40%": LinkFaults(drop=0.40),
    "drop 50%": LinkFaults(drop=0.50),
    "drop 60%": LinkFaults(drop=0.60),
    "drop 70%": LinkFaults(drop=0.70),
    "drop 85%": LinkFaults(drop=0.85),
    "delay 20-50 ms": LinkFaults(delay_s=0.02, jitter_s=0.03),
    "delay 50-100 ms": LinkFaults(delay_s=0.05, jitter_s=0.05),
    "delay 100-200 ms": LinkFaults(delay_s=0.1, jitter_s=0.1),
    "delay 200-400 ms": LinkFaults(delay_s=0.2, jitter_s=0.2),
    "dup 5%": LinkFaults(duplicate=0.05),
    "dup 30%": LinkFaults(duplicate=0.30),
    "reorder 10% (+60 ms)": LinkFaults(reorder=0.10),
    "reorder 30% (+60 ms)": LinkFaults(reorder=0.30),
    "moderate: drop 15%, 20-50 ms, dup 5%, reorder 5%": MODERATE,
    "harsh: drop 30%, 50-100 ms, dup 10%, reorder 10%": HARSH,
}
OUTAGE_START_S = 12.0
OUTAGE_CASES: dict[str, dict] = {
    "outage 1 s": {"length_s": 1.0}, "outage 2 s": {"length_s": 2.0}, "outage 2.8 s": {"length_s": 2.8},
    "outage 3.5 s": {"length_s": 3.5}, "outage 5 s": {"length_s": 5.0},
    "outage 5 s, uplink only": {"length_s": 5.0, "down": False},
    "outage 5 s, downlink only": {"length_s": 5.0, "up": False},
}
RESTART_CASES: dict[str, float] = {"bridge killed, new one 1 s later": 1.0, "bridge killed, new one 3.5 s later": 3.5,
                                   "bridge killed, new one 5 s later": 5.0}


def _fc_end(f: Flight) -> str | None:
    """The FC's own verdict if the flight ended early (collision, leader lost), else None."""
    return f.fc_done.get("end_reason") if f.fc_done.get("failed") else None


def first_setpoint(f: Flight, t0_s: float) -> float | None:
    """FC time of the bridge's first setpoint at or after t0 (as it left the bridge: the proxy's tap)."""
    return next((t for t in f.setpoints_sent_s if t >= t0_s), None)


def run_rate(name: str, faults: LinkFaults, root: Path, duration_s: float, window_s: float, seed: int) -> dict:
    f = fly(root / name.split(":")[0].replace(" ", "_").replace("%", "pc"), duration_s, both(faults), seed)
    return {"case": name, "faults": asdict(faults), **truth_window(f.truth, duration_s - window_s),
            "fc_end": _fc_end(f), "proxy": f.proxy, "bridge_commands": f.bridges[0].get("commands"),
            "bridge_ticks": f.bridges[0].get("ticks"), "fc_setpoints": f.fc_done["fc"]["set_attitude_target"],
            "stale_attitude": f.bridges[0].get("stale_attitude"), "wall_s": f.wall_s}


def run_outage(name: str, spec: dict, root: Path, duration_s: float, seed: int) -> dict:
    length = spec["length_s"]
    f = fly(root / name.replace(" ", "_").replace(",", ""), duration_s,
            outage(OUTAGE_START_S, length, spec.get("up", True), spec.get("down", True)), seed)
    start, end = f.phases_at_s
    before = [t for t in f.setpoints_sent_s if t < start]
    during = [t for t in f.setpoints_sent_s if start <= t < end]
    fs = failsafe_after(f.truth, start)
    fs = fs if fs is not None and fs < end + 0.5 else None  # a failsafe only counts if the outage caused it
    back = first_setpoint(f, end) if spec.get("down", True) else None
    if not spec.get("down", True):  # the bridge never stopped: "again" is the first one the FC received
        back = commanded_after(f.truth, end)
    in_band = in_band_after(f.truth, end)
    return {"case": name, "outage_from_s": start, "outage_to_s": end,
            "last_setpoint_sent_before_s": before[-1] if before else None,
            "setpoints_sent_during": len(during),
            "failsafe_after_s": None if fs is None else fs - start,
            "failsafe_after_last_setpoint_s": None if fs is None or not before else fs - before[-1],
            "commanding_again_after_end_s": None if back is None else back - end,
            "in_band_again_after_end_s": None if in_band is None else in_band - end,
            "fc_end": _fc_end(f), "end": truth_window(f.truth, float(f.truth["t_s"][-1]) - 5.0), "wall_s": f.wall_s,
            "closest_after_m": closest(f.truth, start),
            "bridge_events": [e["event"] for e in f.bridges[0].get("events", [])]}


def run_restart(name: str, gap_s: float, root: Path, duration_s: float, seed: int) -> dict:
    kill = OUTAGE_START_S
    f = fly(root / f"restart_{gap_s:g}", duration_s, None, seed, kill_bridge_s=kill, restart_bridge_s=kill + gap_s)
    fs = failsafe_after(f.truth, f.kill_at_s)
    fs = fs if fs is not None and fs < f.restart_at_s + 0.5 else None
    back = first_setpoint(f, f.restart_at_s)
    in_band = in_band_after(f.truth, f.restart_at_s)
    return {"case": name, "killed_at_s": f.kill_at_s, "restarted_at_s": f.restart_at_s,
            "failsafe_after_kill_s": None if fs is None else fs - f.kill_at_s,
            "commanding_again_after_restart_s": None if back is None else back - f.restart_at_s,
            "in_band_again_after_restart_s": None if in_band is None else in_band - f.restart_at_s,
            "fc_end": _fc_end(f), "end": truth_window(f.truth, float(f.truth["t_s"][-1]) - 5.0),
            "closest_after_m": closest(f.truth, f.kill_at_s),
            "old_bridge_exit": f.bridges[0]["exit"], "new_bridge_exit": f.bridges[-1]["exit"],
            "new_bridge_end": f.bridges[-1].get("end_reason"), "wall_s": f.wall_s}


def _fmt(v, spec=".2f"):
    return "—" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--duration", type=float, default=30.0, help="flight length of the rate cases (FC seconds)")
    p.add_argument("--window", type=float, default=15.0, help="steady-state window at the end (s)")
    p.add_argument("--after", type=float, default=30.0, help="flight after an outage or a restart (s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", help="comma-separated case-name prefixes")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    want = [w.strip() for w in a.only.split(",")] if a.only else None

    def chosen(name: str) -> bool:
        return want is None or any(name.startswith(w) for w in want)

    results = []
    with tempfile.TemporaryDirectory(prefix="link_faults_") as tmp:
        root = Path(tmp)
        for name, faults in RATE_CASES.items():
            if chosen(name):
                results.append(run_rate(name, faults, root, a.duration, a.window, a.seed))
                _progress(results[-1])
        for name, spec in OUTAGE_CASES.items():
            if chosen(name):
                results.append(run_outage(name, spec, root, OUTAGE_START_S + spec["length_s"] + a.after, a.seed))
                _progress(results[-1])
        for name, gap in RESTART_CASES.items():
            if chosen(name):
                results.append(run_restart(name, gap, root, OUTAGE_START_S + gap + a.after, a.seed))
                _progress(results[-1])
    load = os.getloadavg()[0]
    if a.json:
        print(json.dumps({"load_average": load, "results": results}, indent=1))
        return 0
    print(f"\nload average {load:.2f}; realtime flights, seed {a.seed}\n")
    print(f"steady state = the last {a.window:g} s of a {a.duration:g} s flight\n")
    print("| link (both directions) | e_r RMS / max (m) | e_eta RMS / max (deg) | e_xi RMS / max (deg) | in band "
          "| forced roll | setpoints at FC / sent |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        if "faults" in r:
            print(f"| {r['case']} | {r['e_r_m_rms']:.2f} / {r['e_r_m_max']:.2f} | {r['e_eta_deg_rms']:.2f} / "
                  f"{r['e_eta_deg_max']:.2f} | {r['e_xi_deg_rms']:.2f} / {r['e_xi_deg_max']:.2f} | "
                  f"{'yes' if r['in_band'] else 'no (' + r['fc_end'] + ')' if r['fc_end'] else 'no'} | "
                  f"{100 * r['forced_share']:.0f} % | {r['fc_setpoints']} / {r['bridge_commands']} |")
    print(f"\noutages from t = {OUTAGE_START_S:g} s, then {a.after:g} s more\n")
    print("| outage | setpoints sent during | failsafe after (s) | commanding again after end (s) | "
          "in band again after end (s) | closest to the leader after (m) | end in band |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        if "outage_from_s" in r:
            print(f"| {r['case']} | {r['setpoints_sent_during']} | {_fmt(r['failsafe_after_s'])} | "
                  f"{_fmt(r['commanding_again_after_end_s'])} | {_fmt(r['in_band_again_after_end_s'])} | "
                  f"{_fmt(r['closest_after_m'], '.1f')} | {_verdict(r)} |")
        elif "killed_at_s" in r:
            print(f"| {r['case']} | (bridge dead) | {_fmt(r['failsafe_after_kill_s'])} after the kill | "
                  f"{_fmt(r['commanding_again_after_restart_s'])} after the restart | "
                  f"{_fmt(r['in_band_again_after_restart_s'])} after the restart | "
                  f"{_fmt(r['closest_after_m'], '.1f')} | {_verdict(r)} |")
    return 0


def _verdict(r: dict) -> str:
    if r.get("fc_end"):
        return f"no: {r['fc_end']}"
    return "yes" if r["end"]["in_band"] else "no"


def _progress(r: dict) -> None:
    sys.stderr.write(f"{r['case']}: done in {r['wall_s']:.0f} s\n")
    sys.stderr.flush()


if __name__ == "__main__":
    raise SystemExit(main())
