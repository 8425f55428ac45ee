"""System identification of an autopilot in GUIDED: the step plan and the fits (pure numpy).

The flight (``scripts/sysid_autopilot.py``, :mod:`formation_bridge.commands.sysid_flight`) flies a
:func:`step_plan` -- roll steps, airspeed steps up and down, an altitude step up and back --
and records one :class:`LogRow` per ATTITUDE tick. This module fits the lag-with-rate-limit
model of :mod:`formation_bridge.physics.autopilot_profile` (the kinematic world's,
:func:`formation_bridge.sim.kinematic.lag_step`) to each channel of that log:

- roll (phase ``roll``):         delay_s, tau_s, rate_max_deg_s; plus the overshoot of every step;
- airspeed (phase ``airspeed``): tau_s, accel_up_mps2, accel_down_mps2;
- altitude (phase ``altitude``): tau_s, climb_tau_s, climb_rate_max_mps, sink_rate_max_mps.

Each fit simulates the model over the recorded command sequence from the first measured
value, on the recorded sample times (each interval discretised exactly, as the kinematic world
discretises its step), for every candidate of a log-spaced grid at once, and keeps the
candidate of least RMS residual; the grid is refined around the best point (:func:`grid_fit`).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

from formation_bridge.physics.autopilot_profile import AirspeedResponse, AltitudeResponse, RollResponse
from formation_bridge.sim.kinematic import lag_step

GRID_POINTS = {2: 25, 3: 13, 4: 8}
"""Grid points per parameter by number of parameters (~600-4,100 candidates a stage)."""
SEARCH_TOL_LOG = 0.002
"""The pattern search stops when its step is below this in log units (0.2 %)."""
DELAY_OFFSET_S = 0.01
"""The roll fit searches delay + this on its log-spaced grid (a log grid cannot reach 0)."""
ROLL_STEP_MIN_DEG = 5.0
"""A roll-command change at least this large counts as a step (for the overshoot)."""


class Phase(NamedTuple):
    """A segment of the plan: from ``start_s`` (autopilot seconds after the plan's start) on."""

    start_s: float
    name: str
    """``settle``, ``roll``, ``airspeed``, ``altitude`` or ``end`` (the fits use the three middle ones)."""
    roll_deg: float
    airspeed_mps: float
    altitude_offset_m: float
    """Above the altitude at the plan's start."""


class PlanConfig(NamedTuple):
    airspeed_mps: float
    """Base airspeed of the whole plan."""
    airspeed_step_mps: float = 4.0
    altitude_step_m: float = 30.0
    roll_steps_deg: tuple[float, ...] = (20.0, 0.0, -20.0, 0.0, 30.0, -30.0, 30.0, 0.0)
    roll_hold_s: float = 6.0
    turn_roll_deg: float = 15.0
    """Roll held while settling and through the airspeed and altitude steps: a steady turn keeps
    the aircraft circling near where it started (about 180 m radius at 22 m/s) instead of flying
    kilometres away."""
    settle_s: float = 10.0
    airspeed_hold_s: float = 25.0
    altitude_hold_s: float = 35.0


def step_plan(cfg: PlanConfig) -> tuple[Phase, ...]:
    """The phases in order; the last (``end``) marks the plan's end."""
    v0, dv = cfg.airspeed_mps, cfg.airspeed_step_mps
    turn = cfg.turn_roll_deg
    phases = [Phase(0.0, "settle", turn, v0, 0.0)]
    t = cfg.settle_s
    for roll in cfg.roll_steps_deg:
        phases.append(Phase(t, "roll", roll, v0, 0.0))
        t += cfg.roll_hold_s
    for v in (v0 + dv, v0 - dv, v0):
        phases.append(Phase(t, "airspeed", turn, v, 0.0))
        t += cfg.airspeed_hold_s
    for dh in (cfg.altitude_step_m, 0.0):
        phases.append(Phase(t, "altitude", turn, v0, dh))
        t += cfg.altitude_hold_s
    phases.append(Phase(t, "end", turn, v0, 0.0))
    return tuple(phases)


def phase_at(plan: Sequence[Phase], t_s: float) -> Phase:
    """The phase in force ``t_s`` seconds after the plan's start."""
    current = plan[0]
    for ph in plan:
        if ph.start_s <= t_s:
            current = ph
    return current


class LogRow(NamedTuple):
    """One ATTITUDE tick: the commands in force after it and the latest telemetry (SI, autopilot clock)."""

    t_s: float
    phase: str
    roll_cmd_rad: float
    roll_rad: float
    airspeed_cmd_mps: float
    airspeed_mps: float
    altitude_cmd_m: float
    altitude_m: float
    climb_mps: float
    vfr_fresh: bool
    """A VFR_HUD arrived since the previous tick (airspeed, altitude and climb are new)."""


# -- the fitting machinery ----------------------------------------------------------------------------

Simulate = Callable[[tuple[np.ndarray, ...]], np.ndarray]
"""Candidate parameter arrays (K,) each -> simulated signal (T, K)."""


def grid_fit(simulate: Simulate, measured: np.ndarray, bounds: Sequence[tuple[float, float]],
             points: int | None = None) -> tuple[tuple[float, ...], float]:
    """Least-RMS parameters of ``simulate`` against ``measured`` (T,) within ``bounds``: the best
    point of a log-spaced grid, then a pattern search from it over the 3^P neighbours (every
    parameter down, unchanged or up by one step, so a diagonal valley is followed), the step
    halved whenever no neighbour is better, down to :data:`SEARCH_TOL_LOG`. Returns
    (parameters, RMS residual)."""
    points = points or GRID_POINTS.get(len(bounds), 6)
    lo = np.log(np.array([b[0] for b in bounds], dtype=float))
    hi = np.log(np.array([b[1] for b in bounds], dtype=float))

    def rms_of(log_p: np.ndarray) -> np.ndarray:  # (P, K) -> (K,)
        sim = simulate(tuple(np.exp(log_p)))
        return np.sqrt(np.mean((sim - measured[:, None]) ** 2, axis=0))

    axes = [np.linspace(a, b, points) for a, b in zip(lo, hi, strict=True)]
    grid = np.array(list(itertools.product(*axes))).T  # (P, K)
    rms = rms_of(grid)
    k = int(np.argmin(rms))
    best, best_rms = grid[:, k], float(rms[k])
    moves = np.array(list(itertools.product((-1.0, 0.0, 1.0), repeat=len(bounds)))).T  # (P, 3^P)
    step = (hi - lo) / (points - 1)
    while step.max() > SEARCH_TOL_LOG:
        cand = np.clip(best[:, None] + moves * step[:, None], lo[:, None], hi[:, None])
        rms = rms_of(cand)
        k = int(np.argmin(rms))
        if rms[k] < best_rms - 1e-12:
            best, best_rms = cand[:, k], float(rms[k])
        else:
            step = step * 0.5
    return tuple(float(v) for v in np.exp(best)), best_rms


def _alpha(dt_s: np.ndarray, tau_s: np.ndarray) -> np.ndarray:
    """(T-1, K) exact first-order discretisation of each interval for each candidate."""
    return -np.expm1(-dt_s[:, None] / tau_s[None, :])


def delayed(t_s: np.ndarray, cmd: np.ndarray, delay_s: np.ndarray, at_s: np.ndarray) -> np.ndarray:
    """(T, K): the command (``cmd`` (M,) sent at ``t_s`` (M,), held to the next) in force
    ``delay_s`` (K,) before each time of ``at_s`` (T,); before the first, the first command."""
    idx = np.searchsorted(t_s, at_s[:, None] - delay_s[None, :] + 1e-9, side="right") - 1
    return cmd[np.maximum(idx, 0)]


def simulate_lag(t_s: np.ndarray, cmd: np.ndarray, x0: float, tau_s: np.ndarray, up_per_s: np.ndarray,
                 down_per_s: np.ndarray) -> np.ndarray:
    """x' = clip((cmd - x) / tau, -down, +up) over the sample times, the command held from each
    sample to the next; ``cmd`` (T,) or (T, K). Arrays of candidates (K,); returns (T, K), row 0 = x0."""
    dt = np.diff(t_s)
    alpha = _alpha(dt, tau_s)
    out = np.empty((len(t_s), len(tau_s)))
    x = np.full(len(tau_s), float(x0))
    out[0] = x
    for i in range(len(dt)):
        x = x + lag_step(x, cmd[i], alpha[i], down_per_s * dt[i], up_per_s * dt[i])
        out[i + 1] = x
    return out


def simulate_altitude(t_s: np.ndarray, cmd_m: np.ndarray, h0_m: float, climb0_mps: float, tau_s: np.ndarray,
                      climb_tau_s: np.ndarray, climb_max_mps: np.ndarray, sink_max_mps: np.ndarray) -> np.ndarray:
    """The kinematic world's altitude channel: climb demand clip((h_c - h) / tau, -sink, +climb),
    climb rate lagging it by climb_tau, altitude by the interval's mean climb rate. (T, K)."""
    dt = np.diff(t_s)
    alpha = _alpha(dt, climb_tau_s)
    k = len(tau_s)
    h, climb = np.full(k, float(h0_m)), np.full(k, float(climb0_mps))
    out = np.empty((len(t_s), k))
    out[0] = h
    for i in range(len(dt)):
        demand = np.minimum(np.maximum((cmd_m[i] - h) / tau_s, -sink_max_mps), climb_max_mps)
        d_climb = (demand - climb) * alpha[i]
        h = h + (climb + 0.5 * d_climb) * dt[i]
        climb = climb + d_climb
        out[i + 1] = h
    return out


# -- the three channels ---------------------------------------------------------------------------------


def _phase_rows(rows: Sequence[LogRow], phase: str, fresh_only: bool = False) -> list[LogRow]:
    out = [r for r in rows if r.phase == phase and (r.vfr_fresh or not fresh_only)]
    if len(out) < 20:
        raise ValueError(f"too few samples in the {phase} phase ({len(out)}): the flight did not complete it")
    return out


def roll_overshoot_pct(t_s: np.ndarray, cmd: np.ndarray, roll: np.ndarray) -> float:
    """Median over the steps (command changes >= ROLL_STEP_MIN_DEG) of the largest excursion past
    the new command before the next change, % of the step (0 if it never passes it)."""
    change = np.nonzero(np.abs(np.diff(cmd)) >= math.radians(ROLL_STEP_MIN_DEG))[0] + 1
    edges = [*change.tolist(), len(cmd)]
    values = []
    for a, b in itertools.pairwise(edges):
        step = cmd[a] - cmd[a - 1]
        past = (roll[a:b] - cmd[a]) * np.sign(step)
        values.append(max(0.0, float(past.max())) / abs(step) * 100.0)
    return float(np.median(values)) if values else 0.0


def fit_roll(rows: Sequence[LogRow]) -> RollResponse:
    r = _phase_rows(rows, "roll")
    t = np.array([x.t_s for x in r])
    cmd = np.array([x.roll_cmd_rad for x in r])
    roll = np.array([x.roll_rad for x in r])
    t_all = np.array([x.t_s for x in rows])  # the commands before the phase, for the dead time at its start
    cmd_all = np.array([x.roll_cmd_rad for x in rows])

    def sim(p: tuple[np.ndarray, ...]) -> np.ndarray:
        rate = np.radians(p[1])
        return simulate_lag(t, delayed(t_all, cmd_all, p[2] - DELAY_OFFSET_S, t), roll[0], p[0], rate, rate)

    # the delay is searched as DELAY_OFFSET_S + delay on the log grid, so that 0 is reachable
    (tau, rate_deg, delay), rms = grid_fit(sim, roll, [(0.02, 5.0), (5.0, 500.0), (DELAY_OFFSET_S, 1.0)])
    return RollResponse(delay_s=round(max(0.0, delay - DELAY_OFFSET_S), 3), tau_s=tau, rate_max_deg_s=rate_deg,
                        overshoot_pct=roll_overshoot_pct(t, cmd, roll),
                        residual_rms_deg=math.degrees(rms))


def fit_airspeed(rows: Sequence[LogRow]) -> AirspeedResponse:
    r = _phase_rows(rows, "airspeed", fresh_only=True)
    t = np.array([x.t_s for x in r])
    cmd = np.array([x.airspeed_cmd_mps for x in r])
    v = np.array([x.airspeed_mps for x in r])
    (tau, up, down), rms = grid_fit(lambda p: simulate_lag(t, cmd, v[0], p[0], p[1], p[2]), v,
                                    [(0.1, 20.0), (0.1, 20.0), (0.1, 20.0)])
    return AirspeedResponse(tau_s=tau, accel_up_mps2=up, accel_down_mps2=down, residual_rms_mps=rms)


def fit_altitude(rows: Sequence[LogRow]) -> AltitudeResponse:
    r = _phase_rows(rows, "altitude", fresh_only=True)
    t = np.array([x.t_s for x in r])
    cmd = np.array([x.altitude_cmd_m for x in r])
    h = np.array([x.altitude_m for x in r])

    def sim(p: tuple[np.ndarray, ...]) -> np.ndarray:
        return simulate_altitude(t, cmd, h[0], r[0].climb_mps, p[0], p[1], p[2], p[3])

    (tau, climb_tau, climb_max, sink_max), rms = grid_fit(sim, h, [(0.3, 30.0), (0.05, 10.0), (0.5, 20.0),
                                                                   (0.5, 20.0)])
    return AltitudeResponse(tau_s=tau, climb_tau_s=climb_tau, climb_rate_max_mps=climb_max,
                            sink_rate_max_mps=sink_max, residual_rms_m=rms)
