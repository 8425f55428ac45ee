#!/usr/bin/env python3
"""Cross-check the kinematic world against the JSBSim twin and fit its autopilot response.

    python scripts/calibrate_kinematic.py [--airframe aerosonde] [--scenario racetrack] [--no-write] [--json]

Method (docs/calibration.md):

1. Truth: JSBSim twins (formation_bridge.sim.jsbsim_world.JSBSimWorld, one per follower setpoint
   sequence) fly 5 s of straight settle, then 60 s of a sequence - roll steps, held turns at
   20/30/45 deg, airspeed steps up and down, altitude steps - while every leader flies the
   scenario's programme. Every control step's truth (kinematic layout: position, airspeed,
   course, climb rate, roll) and every command is recorded.
2. Replay: each 60 s run is cut into two 30 s windows. The kinematic model
   (formation_bridge.sim.kinematic.transition) starts every window from the JSBSim truth at the
   window's start and is driven open loop by the same leader and follower commands.
3. Divergence: the relative state (r, eta_l, xi_f) of replay vs truth over each window, RMS
   and at the window's end.
4. Fit (numpy only): the channels of the lag model are decoupled, so each pair of parameters
   is fitted to its own signal by a 2-D grid search refined twice around the best point:
   (roll_tau_s, roll_rate_max_deg_s) to roll of both aircraft, (airspeed_tau_s,
   accel_max_mps2) to airspeed of both, (climb_tau_s, altitude_gain_per_s) to the follower's
   altitude. Every candidate of a grid is one more column of the batched kinematic state, so
   a whole grid is one array pass. The fitted values (rounded to 3 significant digits) are
   written into the ``response:`` section of ``aircraft/<airframe>/airframe.yaml``.

"Before" is the hand-set prior (formation_bridge.physics.airframe.Response defaults), so a rerun
reproduces the same report. Deterministic: fixed start states, no random draws.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import sys
import time
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.airframe import Airframe, Response, airframe_dir, load_airframe
from formation_bridge.physics.relative import formation_offset_ned, relative_state, velocity_ned, wrap_pi
from formation_bridge.scenarios import ProgramTable, load_scenario, sample_program
from formation_bridge.sim.jsbsim_world import JSBSimWorld
from formation_bridge.sim.kinematic import CLIMB_, D_, FOLLOWER, LEADER, N_, PHI_, V_, params_for, transition

CONTROL_HZ = 20.0
SETTLE_S = 5.0
RUN_S = 60.0
WINDOW_S = 30.0
ALTITUDE_M = 300.0
AIRSPEED_MPS = 24.0
FOLLOWER_START = (40.0, math.radians(225.0), 0.0)
"""Follower's start relative to the leader: range m, eta_l rad, xi_f rad."""
GRID = 15
"""Grid points per parameter and refinement stage."""
REFINE_STAGES = 3
FIT_PAIRS = {
    "roll": (("roll_tau_s", 0.03, 1.0), ("roll_rate_max_deg_s", 20.0, 400.0)),
    "airspeed": (("airspeed_tau_s", 0.3, 6.0), ("accel_max_mps2", 0.3, 6.0)),
    "climb": (("climb_tau_s", 0.1, 5.0), ("altitude_gain_per_s", 0.05, 1.5)),
}
"""Channel -> the two Response fields fitted on it, each with its initial search range (log-spaced)."""


class Step(NamedTuple):
    """A follower setpoint from ``t_s`` (seconds after the settle) on."""

    t_s: float
    roll_deg: float = 0.0
    airspeed_mps: float = AIRSPEED_MPS
    altitude_offset_m: float = 0.0
    """Above the altitude at the end of the settle."""


SEQUENCES: dict[str, tuple[Step, ...]] = {
    "roll_steps": tuple(Step(5.0 * k, roll) for k, roll in
                        enumerate((0, 30, 0, -30, 15, -15, 45, 0, -45, 20, -20, 0))),
    "turn_20": (Step(0.0), Step(2.0, 20.0)),
    "turn_30": (Step(0.0), Step(2.0, -30.0)),
    "turn_45": (Step(0.0), Step(2.0, 45.0)),
    "airspeed_steps": (Step(0.0), Step(2.0, 0, 30.0), Step(15.0, 0, 20.0), Step(30.0, 0, 32.0),
                       Step(45.0, 0, 18.5)),
    "altitude_steps": (Step(0.0), Step(2.0, 0, AIRSPEED_MPS, 20.0), Step(17.0, 0, AIRSPEED_MPS, -10.0),
                       Step(32.0, 0, AIRSPEED_MPS, 30.0), Step(47.0, 0, AIRSPEED_MPS, 0.0)),
}


class Record(NamedTuple):
    """JSBSim truth and the commands that produced it, per control step (T+1 states, T commands)."""

    x: np.ndarray
    """(T+1, 7, 2, N) states, kinematic layout."""
    leader_cmd: np.ndarray
    """(T, 3, N) leader roll rad, airspeed m/s, climb m/s."""
    follower_cmd: np.ndarray
    """(T, 3, N) follower roll rad, airspeed m/s, altitude m (up)."""


def setpoints_at(seq: tuple[Step, ...], t_s: float, base_altitude_m: float) -> tuple[float, float, float]:
    """The active step of a sequence at t_s: (roll rad, airspeed m/s, altitude m)."""
    active = [s for s in seq if s.t_s <= t_s] or [seq[0]]
    s = active[-1]
    return math.radians(s.roll_deg), s.airspeed_mps, base_altitude_m + s.altitude_offset_m


def fly_jsbsim(airframe: Airframe, program: list, names: list[str]) -> Record:
    """Settle, then fly every sequence (one JSBSim twin each) with the leader on ``program``."""
    n = len(names)
    dt = 1.0 / CONTROL_HZ
    world = JSBSimWorld(airframe, n, dt)
    world.program = ProgramTable([program] * n)
    x0 = np.zeros((7, 2, n))
    p_l = np.array([0.0, 0.0, -ALTITUDE_M])
    x0[[N_, 1, D_], LEADER] = p_l[:, None]
    x0[[N_, 1, D_], FOLLOWER] = formation_offset_ned(p_l, 0.0, *FOLLOWER_START)[:, None]
    x0[V_] = AIRSPEED_MPS
    x0[PHI_, LEADER] = program[0].roll_rad
    x0[CLIMB_, LEADER] = program[0].climb_mps
    world.set_state(np.ones(n, dtype=bool), x0, np.zeros((3, n)))
    for _ in range(int(round(SETTLE_S * CONTROL_HZ))):
        world.step(np.zeros(n), np.full(n, AIRSPEED_MPS), None)
    base_alt = -world.x[D_, FOLLOWER].copy()
    steps = int(round(RUN_S * CONTROL_HZ))
    xs = [world.x.copy()]
    lc, fc = np.zeros((steps, 3, n)), np.zeros((steps, 3, n))
    for k in range(steps):
        t = k * dt
        lead = world.program.commands(world.t_s)
        lc[k] = lead.roll_rad, lead.airspeed_mps, lead.climb_mps
        for i, name in enumerate(names):
            fc[k, :, i] = setpoints_at(SEQUENCES[name], t, base_alt[i])
        world.step(fc[k, 0], fc[k, 1], fc[k, 2])
        xs.append(world.x.copy())
    if world.failed.any():
        raise RuntimeError(f"a JSBSim run ended early: {world.end_reason}")
    return Record(np.array(xs), lc, fc)


def windows(rec: Record) -> Record:
    """Cut each run into WINDOW_S windows: states (W+1, 7, 2, M), commands (W, 3, M), M = runs x windows."""
    w = int(round(WINDOW_S * CONTROL_HZ))
    k = rec.leader_cmd.shape[0] // w
    x = np.concatenate([rec.x[j * w:(j + 1) * w + 1] for j in range(k)], axis=-1)
    lc = np.concatenate([rec.leader_cmd[j * w:(j + 1) * w] for j in range(k)], axis=-1)
    fc = np.concatenate([rec.follower_cmd[j * w:(j + 1) * w] for j in range(k)], axis=-1)
    return Record(x, lc, fc)


def replay(airframe: Airframe, responses: list[Response], win: Record) -> np.ndarray:
    """Kinematic replay of every window for every candidate response: (W+1, 7, 2, C*M) states,
    candidate-major (column c*M + m is candidate c on window m)."""
    m = win.x.shape[-1]
    c = len(responses)
    dt = 1.0 / CONTROL_HZ
    per = [params_for(dataclasses.replace(airframe, response=r), dt, (2, m)) for r in responses]
    params = type(per[0])(*(np.concatenate(fields, axis=-1) for fields in zip(*per, strict=True)))
    x = np.tile(win.x[0], (1, 1, c))
    lc, fc = np.tile(win.leader_cmd, (1, 1, c)), np.tile(win.follower_cmd, (1, 1, c))
    wind = np.zeros((3, c * m))
    cmd = np.zeros((3, 2, c * m))
    out = [x]
    for k in range(lc.shape[0]):
        cmd[:, LEADER] = lc[k]
        cmd[0, FOLLOWER], cmd[1, FOLLOWER] = fc[k, 0], fc[k, 1]
        cmd[2, FOLLOWER] = params.altitude_gain[FOLLOWER] * (fc[k, 2] + x[D_, FOLLOWER])
        x = transition(x, cmd, params, wind, dt)
        out.append(x)
    return np.array(out)


def _rel(x: np.ndarray):
    """Relative state of trajectories (..., 7, 2, M)."""
    def pv(k):
        a = x[..., :, k, :]
        p = np.stack([a[..., N_, :], a[..., 1, :], a[..., D_, :]], axis=-1)
        gamma = np.arcsin(np.clip(a[..., CLIMB_, :] / a[..., V_, :], -1, 1))
        return p, velocity_ned(a[..., V_, :], a[..., 4, :], gamma)
    p_l, v_l = pv(LEADER)
    p_f, v_f = pv(FOLLOWER)
    return relative_state(p_l, v_l, p_f, v_f)


def divergence(kin: np.ndarray, truth: np.ndarray) -> dict[str, np.ndarray]:
    """Per window (M,): RMS and end-of-window |error| of r (m), eta_l and xi_f (deg)."""
    a, b = _rel(kin), _rel(truth)
    err = {"r_m": a.r - b.r, "eta_l_deg": np.degrees(wrap_pi(a.eta_l - b.eta_l)),
           "xi_f_deg": np.degrees(a.xi_f - b.xi_f)}
    out = {}
    for key, e in err.items():
        out[f"{key}_rms"] = np.sqrt(np.mean(e * e, axis=0))
        out[f"{key}_end"] = np.abs(e[-1])
    return out


def channel_cost(kin: np.ndarray, truth: np.ndarray, channel: str, c: int) -> np.ndarray:
    """RMS error (c,) of one channel's signal over every window: roll deg, airspeed m/s, altitude m."""
    t = np.tile(truth, (1, 1, 1, c))
    if channel == "roll":
        e = np.degrees(kin[:, PHI_] - t[:, PHI_])
    elif channel == "airspeed":
        e = kin[:, V_] - t[:, V_]
    else:
        e = (kin[:, D_] - t[:, D_])[:, FOLLOWER:FOLLOWER + 1]
    m = truth.shape[-1]
    sq = (e * e).reshape(e.shape[0], e.shape[1], c, m)
    return np.sqrt(sq.mean(axis=(0, 1, 3)))


def fit(airframe: Airframe, win: Record, start: Response) -> tuple[Response, dict[str, float]]:
    """Grid search per channel, refined REFINE_STAGES times around the best point (log space)."""
    best = start
    costs = {}
    for channel, ((name_a, lo_a, hi_a), (name_b, lo_b, hi_b)) in FIT_PAIRS.items():
        la, ha, lb, hb = math.log(lo_a), math.log(hi_a), math.log(lo_b), math.log(hi_b)
        for _ in range(REFINE_STAGES):
            ga, gb = np.meshgrid(np.linspace(la, ha, GRID), np.linspace(lb, hb, GRID), indexing="ij")
            cands = [dataclasses.replace(best, **{name_a: float(math.exp(a)), name_b: float(math.exp(b))})
                     for a, b in zip(ga.ravel(), gb.ravel(), strict=True)]
            cost = channel_cost(replay(airframe, cands, win), win.x, channel, len(cands))
            j = int(np.argmin(cost))
            best = cands[j]
            step_a, step_b = (ha - la) / (GRID - 1), (hb - lb) / (GRID - 1)
            ca, cb = math.log(getattr(best, name_a)), math.log(getattr(best, name_b))
            la, ha, lb, hb = ca - step_a, ca + step_a, cb - step_b, cb + step_b
        costs[channel] = float(cost[j])
    return best, costs


def rounded(r: Response) -> Response:
    return Response(**{f.name: float(f"{getattr(r, f.name):.3g}") for f in dataclasses.fields(Response)})


def write_response(airframe_name: str, r: Response, costs: dict[str, float]) -> str:
    """Replace the ``response:`` block (the file's last section) and its header comment."""
    path = airframe_dir(airframe_name) / "airframe.yaml"
    text = path.read_text()
    signal = {"roll": ("roll of both aircraft", "deg"), "airspeed": ("airspeed of both aircraft", "m/s"),
              "climb": ("follower altitude", "m")}
    lines = ["response:"]
    for channel, ((name_a, *_), (name_b, *_)) in FIT_PAIRS.items():
        what, unit = signal[channel]
        lines.append(f"  # fitted to the {what}: RMS residual {costs[channel]:.3g} {unit}")
        lines += [f"  {name}: {getattr(r, name):g}" for name in (name_a, name_b)]
    block = "\n".join(lines) + "\n"
    if not re.search(r"^response:\n(?:  .*\n?)*", text, flags=re.M):
        raise SystemExit(f"{path}: no response: section to replace")
    text = re.sub(r"^response:\n(?:  .*\n?)*", block, text, flags=re.M)
    text = re.sub(r"^# response:.*\n(?:# (?!envelope).*\n)*",
                  "# response: kinematic stand-in of the closed-loop autopilot (formation_bridge.sim.kinematic),\n"
                  "# fitted to the JSBSim twin by scripts/calibrate_kinematic.py: per channel, a grid search\n"
                  "# on 30 s open-loop replays of roll steps, turns, airspeed and altitude steps\n"
                  "# (docs/calibration.md has the method and the divergence before/after).\n",
                  text, flags=re.M)
    path.write_text(text)
    return str(path)


def summarise(div: dict[str, np.ndarray], names: list[str], k: int) -> dict:
    per = {}
    for i, name in enumerate(names):
        cols = [j * len(names) + i for j in range(k)]  # window j of run i
        per[name] = {key: round(float(np.max(v[cols])), 3) for key, v in div.items()}
    overall = {f"mean_{key}": round(float(np.mean(v)), 3) for key, v in div.items()}
    overall.update({f"max_{key}": round(float(np.max(v)), 3) for key, v in div.items()})
    return {"per_sequence_worst_window": per, "overall": overall}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--airframe", default="aerosonde")
    parser.add_argument("--scenario", default="racetrack", help="the leader's scenario (its programme is flown)")
    parser.add_argument("--no-write", action="store_true", help="report only; leave airframe.yaml as it is")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    args = parser.parse_args()

    t0 = time.perf_counter()
    airframe = load_airframe(args.airframe)
    scenario = load_scenario(args.scenario, airframe)
    program = sample_program(scenario, np.random.default_rng(0))  # fixed values: draws nothing
    names = list(SEQUENCES)
    rec = fly_jsbsim(airframe, program, names)
    t_jsbsim = time.perf_counter() - t0
    win = windows(rec)
    k = win.x.shape[-1] // len(names)

    prior = Response()
    current = airframe.response
    fitted, _ = fit(airframe, win, prior)
    fitted = rounded(fitted)
    results = {}
    for label, resp in (("before", prior), ("current_yaml", current), ("after", fitted)):
        kin = replay(airframe, [resp], win)
        results[label] = {
            "response": dataclasses.asdict(resp),
            "channel_rms": {ch: round(float(channel_cost(kin, win.x, ch, 1)[0]), 4) for ch in FIT_PAIRS},
            "divergence": summarise(divergence(kin, win.x), names, k),
        }
    path = None if args.no_write else write_response(args.airframe, fitted, results["after"]["channel_rms"])
    report = {"airframe": args.airframe, "scenario": args.scenario, "sequences": names,
              "windows": int(win.x.shape[-1]), "window_s": WINDOW_S, **results, "written": path,
              "jsbsim_s": round(t_jsbsim, 2), "wall_s": round(time.perf_counter() - t0, 2)}

    out = sys.stderr
    print(f"JSBSim truth: {len(names)} runs x {RUN_S:g} s, {win.x.shape[-1]} windows of {WINDOW_S:g} s "
          f"({t_jsbsim:.1f} s wall); leader: {args.scenario}", file=out)
    for label in ("before", "after"):
        r = results[label]
        print(f"\n{label}: " + ", ".join(f"{k_}={v:g}" for k_, v in r["response"].items()), file=out)
        print("  channel RMS: " + ", ".join(f"{k_} {v:g}" for k_, v in r["channel_rms"].items())
              + " (deg, m/s, m)", file=out)
        print(f"  {'sequence (worst window)':24s} {'r rms/end m':>14s} {'eta_l rms/end deg':>18s} "
              f"{'xi_f rms/end deg':>17s}", file=out)
        rows = {**r["divergence"]["per_sequence_worst_window"]}
        for name, d in rows.items():
            print(f"  {name:24s} {d['r_m_rms']:6.2f} /{d['r_m_end']:6.2f} {d['eta_l_deg_rms']:8.2f} /"
                  f"{d['eta_l_deg_end']:7.2f} {d['xi_f_deg_rms']:7.2f} /{d['xi_f_deg_end']:7.2f}", file=out)
        o = r["divergence"]["overall"]
        print(f"  {'mean over windows':24s} {o['mean_r_m_rms']:6.2f} /{o['mean_r_m_end']:6.2f} "
              f"{o['mean_eta_l_deg_rms']:8.2f} /{o['mean_eta_l_deg_end']:7.2f} {o['mean_xi_f_deg_rms']:7.2f} /"
              f"{o['mean_xi_f_deg_end']:7.2f}", file=out)
    print(f"\n{'wrote ' + path if path else 'airframe.yaml left unchanged (--no-write)'}; "
          f"{report['wall_s']:.1f} s wall", file=out)
    if args.json:
        print(json.dumps(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
