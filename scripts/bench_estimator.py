#!/usr/bin/env python3
"""Accuracy and cost of the relative-state EKF against the raw measurement inversion.

In the kinematic world (formation_bridge.sim.kinematic) the leader flies a scenario's programme
and the follower holds a slowly moving formation point (range 30 +- 5 m, eta_l 225 +- 10 deg)
with a truth-fed guidance law, so the estimator is judged open loop on a formation-like path.
The sensor is the env's model (formation_bridge.sensors: body-frame noise of the profile,
rate, latency, dropouts), the leader's broadcast heading carries sigma_eta_rad and both
airspeeds and climb rates sigma_v_mps, as FormationVecEnv does. "raw" is what the env
observes: measurement_to_relative of the last delivered sample (held, latency included).
"ekf" is RelativeEstimator fed the same messages every control tick.

    python scripts/bench_estimator.py [--profiles paper lidar stereo] [--scenario circle_paper]
        [--worlds 8] [--duration 120] [--seed 0] [--bias 1.0] [--json]

Each profile is run with the 6-state (default) and the 4-state filter, without and with a
constant error of ``--bias`` m/s on the leader's broadcast airspeed (a calibration error the
filter does not model: what the bias states are for).

The simulation helper :func:`simulate` is also used by tests/test_estimator.py.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from typing import NamedTuple

import numpy as np

from formation_bridge.control.estimator import (
    EstimatorParams,
    Inputs,
    Measurement,
    RelativeEstimator,
    initialize,
    predict,
    update,
)
from formation_bridge.physics.airframe import G_MPS2, load_airframe
from formation_bridge.physics.relative import formation_offset_ned, relative_state, wrap_pi
from formation_bridge.scenarios import ProgramTable, load_scenario, sample_program
from formation_bridge.sensors import (
    BodyMeasurement,
    SensorProfile,
    SensorTiming,
    add_noise,
    measure_body,
    measurement_to_relative,
    sensor_profile,
)
from formation_bridge.sim.kinematic import CHI_, D_, E_, FOLLOWER, LEADER, N_, PHI_, V_, KinematicWorld

DT_S = 0.05
WARMUP_S = 10.0


class SimResult(NamedTuple):
    """Per control tick (T,) and world (N,): truth, raw inversion and EKF estimate."""

    t_s: np.ndarray
    """(T,) s."""
    truth: np.ndarray
    """(T, N, 4): r (m), eta_l, eta_f, xi_f (rad)."""
    raw: np.ndarray
    """(T, N, 4) held raw inversion (NaN before the first delivery)."""
    est: np.ndarray
    """(T, N, 4) EKF estimate (NaN before initialisation)."""
    sigma: np.ndarray
    """(T, N, 4) the EKF's 1-sigma of r, eta_l, eta_f, xi_f."""
    nees: np.ndarray
    """(T, N) normalised estimation error squared of (d, chi_l), 4 dof (NaN before initialisation)."""
    step_us: np.ndarray
    """Wall time of each estimator tick (all messages of the tick + estimate), µs."""
    accepted: np.ndarray
    """(T, N) bool: a measurement was fused at this tick."""
    arrived: np.ndarray
    """(T, N) bool: a measurement arrived at this tick."""


def _guidance(world: KinematicWorld, t_s: float, r_d: np.ndarray, eta_d: np.ndarray):
    """Truth-fed formation keeping: (roll_cmd, airspeed_cmd, altitude_cmd), each (N,)."""
    x = world.x
    p_l = x[[N_, E_, D_], LEADER].T
    p_f = x[[N_, E_, D_], FOLLOWER].T
    chi_l, v_l, phi_l = x[CHI_, LEADER], x[V_, LEADER], x[PHI_, LEADER]
    chi_f, v_f = x[CHI_, FOLLOWER], x[V_, FOLLOWER]
    w_l = G_MPS2 * np.tan(phi_l) / v_l
    p_d = formation_offset_ned(p_l, chi_l, r_d, eta_d, np.zeros_like(r_d))
    off = p_d - p_l
    vel = np.stack([v_l * np.cos(chi_l) - w_l * off[:, 1], v_l * np.sin(chi_l) + w_l * off[:, 0]], axis=-1)
    vel = vel + 0.3 * (p_d - p_f)[:, :2]
    airspeed_cmd = np.hypot(vel[:, 0], vel[:, 1])
    course_cmd = np.arctan2(vel[:, 1], vel[:, 0])
    w_cmd = w_l + 0.8 * wrap_pi(course_cmd - chi_f)
    roll_cmd = np.clip(np.arctan(v_f * w_cmd / G_MPS2), -0.7, 0.7)
    return roll_cmd, airspeed_cmd, -p_l[:, 2]


def simulate(profile: SensorProfile, *, scenario: str = "circle_paper", n_worlds: int = 8,
             duration_s: float = 60.0, seed: int = 0, params: EstimatorParams | None = None,
             naive_latency: bool = False, dropout_s: tuple[float, float] | None = None,
             outlier_ticks: tuple[int, ...] = (), moving_setpoint: bool = True,
             airspeed_bias_l_mps: float = 0.0) -> SimResult:
    """Fly ``n_worlds`` seeded pairs for ``duration_s`` and run one estimator per world.

    ``naive_latency``: feed each measurement as if sampled at arrival with the attitude then
    (what a bridge that ignores latency does). ``dropout_s``: no measurement is delivered in
    [t0, t1). ``outlier_ticks``: the measurement delivered at these ticks gets 3x its range
    and +20 deg of azimuth. ``airspeed_bias_l_mps``: a constant error on the leader's
    broadcast airspeed (calibration; not in the filter's model).
    """
    rng = np.random.default_rng(seed)
    airframe = load_airframe()
    scn = load_scenario(scenario, airframe)
    n = n_worlds
    world = KinematicWorld(airframe, n, DT_S)
    programs = [sample_program(scn, rng) for _ in range(n)]
    world.program = ProgramTable(programs)
    # Start both aircraft established in formation, at random courses.
    chi0 = rng.uniform(0, 2 * np.pi, n)
    x0 = np.zeros((7, 2, n))
    p_l = np.stack([np.zeros(n), np.zeros(n), np.full(n, -scn.leader.start.altitude_m)], axis=-1)
    p_f = formation_offset_ned(p_l, chi0, np.full(n, 30.0), np.full(n, math.radians(225.0)), np.zeros(n))
    x0[[N_, E_, D_], LEADER] = p_l.T
    x0[[N_, E_, D_], FOLLOWER] = p_f.T
    x0[V_] = scn.leader.start.airspeed_mps
    x0[CHI_] = chi0
    x0[PHI_] = [p[0].roll_rad for p in programs]
    world.set_state(np.ones(n, dtype=bool), x0, np.zeros((3, n)))
    params = params or EstimatorParams.from_profile(profile)
    estimators = [RelativeEstimator(params) for _ in range(n)]
    timing = SensorTiming(profile, DT_S, n)
    steps = int(round(duration_s / DT_S))
    ring_meas = np.zeros((steps + 1, 3, n))
    ring_att = np.zeros((steps + 1, 3, n))
    ring_raw = np.zeros((steps + 1, 4, n))
    shape = (steps, n, 4)
    truth, raw, est, sig = (np.full(shape, np.nan) for _ in range(4))
    nees = np.full((steps, n), np.nan)
    accepted = np.zeros((steps, n), dtype=bool)
    arrived_log = np.zeros((steps, n), dtype=bool)
    step_us = []
    held = np.full((4, n), np.nan)
    sv = profile.sigma_v_mps
    for k in range(steps):
        t = k * DT_S
        if k > 0:
            phase = 2 * np.pi * t
            r_d = np.full(n, 30.0 + (5.0 * np.sin(phase / 60.0) if moving_setpoint else 0.0))
            eta_d = np.full(n, math.radians(225.0 + (10.0 * np.sin(phase / 45.0) if moving_setpoint else 0.0)))
            roll_c, v_c, alt_c = _guidance(world, t, r_d, eta_d)
            world.step(roll_c, v_c, alt_c)
        lead, fol = world.leader, world.follower
        rel = relative_state(lead.position_ned, lead.velocity_air_ned, fol.position_ned, fol.velocity_air_ned)
        truth[k] = np.stack([rel.r, rel.eta_l, rel.eta_f, rel.xi_f], axis=-1)
        # Sensor sample of this tick (the env's model), and its raw inversion.
        m = add_noise(measure_body(lead.position_ned, fol.position_ned, fol.phi_rad, fol.gamma_rad, fol.chi_rad),
                      profile, rng)
        heading_l = lead.chi_rad + profile.sigma_eta_rad * rng.standard_normal(n)
        mr = measurement_to_relative(BodyMeasurement(*m), fol.phi_rad, fol.gamma_rad, fol.chi_rad, heading_l)
        ring_meas[k] = np.stack(m)
        ring_att[k] = np.stack([fol.phi_rad, fol.gamma_rad, fol.chi_rad])
        ring_raw[k] = np.stack(mr)
        arrived, source = timing.step(rng)
        if dropout_s is not None and dropout_s[0] <= t < dropout_s[1]:
            arrived = np.zeros(n, dtype=bool)
        arrived_log[k] = arrived
        held = np.where(arrived, ring_raw[np.maximum(source, 0), :, np.arange(n)].T, held)
        raw[k] = held.T
        noise = rng.standard_normal((4, n))
        v_f_in, v_l_in = fol.airspeed_mps + sv * noise[0], lead.airspeed_mps + sv * noise[1] + airspeed_bias_l_mps
        c_f_in, c_l_in = fol.climb_mps + sv * noise[2], lead.climb_mps + sv * noise[3]
        # Python floats, as pymavlink delivers them (numpy scalars would slow the float code ~2x).
        att_f = np.stack([fol.phi_rad, fol.gamma_rad, fol.chi_rad]).T.tolist()
        lead_in = np.stack([lead.phi_rad, heading_l, v_l_in, c_l_in]).T.tolist()
        fol_in = np.stack([v_f_in, c_f_in]).T.tolist()
        d_true = (fol.position_ned - lead.position_ned).tolist()
        for i, e in enumerate(estimators):
            phi_l, hdg_l, va_l, cl_l = lead_in[i]
            meas = None
            if arrived[i]:
                j = int(source[i])
                rm, az, el = ring_meas[j, :, i].tolist()
                if k in outlier_ticks:
                    rm, az = 3.0 * rm, az + math.radians(20.0)
                meas = (j * DT_S if not naive_latency else t, rm, az, el)
            a = time.perf_counter()
            e.on_attitude(t, *att_f[i])
            e.on_vfr_hud(t, *fol_in[i])
            e.on_leader_vfr_hud(t, va_l, cl_l)
            e.on_leader_attitude(t, phi_l, hdg_l)
            if meas is not None:
                accepted[k, i] = e.on_measurement(t, *meas)
            out = e.estimate()
            step_us.append((time.perf_counter() - a) * 1e6)
            if out is not None:
                est[k, i] = (out.r, out.eta_l, out.eta_f, out.xi_f)
                sig[k, i] = (out.sigma_r, out.sigma_eta_l, out.sigma_eta_f, out.sigma_xi_f)
                # NEES of (d, chi_l): the bias states have no truth here (marginal P block).
                err = np.array([*d_true[i], lead.chi_rad[i]]) - e.state.xhat[:4]
                err[3] = wrap_pi(err[3])
                nees[k, i] = float(err @ np.linalg.solve(e.state.P[:4, :4], err))
    t_axis = np.arange(steps) * DT_S
    return SimResult(t_axis, truth, raw, est, sig, nees, np.asarray(step_us), accepted, arrived_log)


def errors(result: SimResult, which: str, warmup_s: float = WARMUP_S) -> np.ndarray:
    """Errors of ``which`` ("raw" or "est") after the warm-up, (T', N, 4): r m; angles rad (wrapped)."""
    values = getattr(result, which)
    keep = result.t_s >= warmup_s
    e = values[keep] - result.truth[keep]
    e[..., 1:3] = wrap_pi(e[..., 1:3])
    return e


def rms(e: np.ndarray) -> np.ndarray:
    """RMS over ticks and worlds of each column (4,)."""
    return np.sqrt(np.nanmean(e**2, axis=(0, 1)))


def core_step_us(profile: SensorProfile, repeats: int = 5000, estimate_bias: bool = True) -> float:
    """Median µs of one functional predict + update (accepted) of one world.

    The pair flies straight and parallel 30 m apart, so every fix is consistent with the
    state and takes the full update path (no gate refusals, no re-initialisations).
    """
    params = EstimatorParams.from_profile(profile, estimate_bias=estimate_bias)
    att = (0.0, 0.0, 1.0)
    p_l, p_f = np.array([0.0, 0.0, -300.0]), np.array([-20.0, -20.0, -300.0])
    mb = measure_body(p_l, p_f, *att)
    m = Measurement(0.0, float(mb.range_m), float(mb.azimuth_rad), float(mb.elevation_rad), *att)
    state = initialize(m, 1.0, params)
    inputs = Inputs(24.0, 0.0, 0.0, 1.0, 24.0, 0.0, 0.0, 0.0, 0.0)
    times = []
    t = 0.0
    n_accepted = 0
    for _ in range(repeats):
        t += DT_S
        a = time.perf_counter()
        state = predict(state, inputs, t, params)
        state, accepted = update(state, m._replace(t_s=t - DT_S), params)
        times.append(time.perf_counter() - a)
        n_accepted += accepted
    assert n_accepted == repeats, "core_step_us: every fix should be accepted"
    return float(np.median(times) * 1e6)


def _row(res: SimResult) -> dict:
    e_raw, e_est = errors(res, "raw"), errors(res, "est")
    keep = res.t_s >= WARMUP_S
    r_raw, r_est = rms(e_raw), rms(e_est)
    return dict(
        raw_range_rms_m=r_raw[0], ekf_range_rms_m=r_est[0],
        raw_range_median_m=float(np.nanmedian(np.abs(e_raw[..., 0]))),
        ekf_range_median_m=float(np.nanmedian(np.abs(e_est[..., 0]))),
        raw_eta_l_deg=math.degrees(r_raw[1]), ekf_eta_l_deg=math.degrees(r_est[1]),
        raw_eta_f_deg=math.degrees(r_raw[2]), ekf_eta_f_deg=math.degrees(r_est[2]),
        raw_xi_f_deg=math.degrees(r_raw[3]), ekf_xi_f_deg=math.degrees(r_est[3]),
        mean_nees=float(np.nanmean(res.nees[keep])),
        tick_us_median=float(np.median(res.step_us)),
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profiles", nargs="+", default=["paper", "lidar", "stereo"])
    ap.add_argument("--scenario", default="circle_paper")
    ap.add_argument("--worlds", type=int, default=8)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bias", type=float, default=1.0,
                    help="leader airspeed calibration error (m/s) of the robustness table")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for name in args.profiles:
        profile = sensor_profile(name)
        for bias in (0.0, args.bias):
            for states in (6, 4):
                params = EstimatorParams.from_profile(profile, estimate_bias=states == 6)
                res = simulate(profile, scenario=args.scenario, n_worlds=args.worlds, duration_s=args.duration,
                               seed=args.seed, params=params, airspeed_bias_l_mps=bias)
                rows.append(dict(profile=name, states=states, airspeed_bias_l_mps=bias, **_row(res),
                                 core_step_us_median=core_step_us(profile) if states == 6 else
                                 core_step_us(profile, estimate_bias=False)))
    cmd = "python scripts/bench_estimator.py " + " ".join(sys.argv[1:] if argv is None else argv)
    if args.json:
        print(json.dumps({"command": cmd.strip(), "scenario": args.scenario, "worlds": args.worlds,
                          "duration_s": args.duration, "warmup_s": WARMUP_S, "rows": rows}, indent=1))
        return 0
    print(f"# {cmd.strip()}")
    print(f"# scenario {args.scenario}, {args.worlds} worlds x {args.duration:.0f} s, errors after {WARMUP_S:.0f} s; "
          f"python {platform.python_version()}, numpy {np.__version__}")
    print("\n| profile | states | leader V bias m/s | range RMS m raw / EKF (x) | range median abs m raw / EKF "
          "| eta_l RMS deg raw / EKF (x) | xi_f RMS deg raw / EKF (x) | eta_f RMS deg raw / EKF "
          "| mean NEES (4 dof) | µs/tick | µs predict+update |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['profile']} | {r['states']} | {r['airspeed_bias_l_mps']:g} "
              f"| {r['raw_range_rms_m']:.3f} / {r['ekf_range_rms_m']:.3f} "
              f"({r['raw_range_rms_m'] / r['ekf_range_rms_m']:.0f}x) "
              f"| {r['raw_range_median_m']:.3f} / {r['ekf_range_median_m']:.3f} "
              f"| {r['raw_eta_l_deg']:.3f} / {r['ekf_eta_l_deg']:.3f} ({r['raw_eta_l_deg'] / r['ekf_eta_l_deg']:.1f}x) "
              f"| {r['raw_xi_f_deg']:.3f} / {r['ekf_xi_f_deg']:.3f} ({r['raw_xi_f_deg'] / r['ekf_xi_f_deg']:.1f}x) "
              f"| {r['raw_eta_f_deg']:.3f} / {r['ekf_eta_f_deg']:.3f} | {r['mean_nees']:.2f} "
              f"| {r['tick_us_median']:.0f} | {r['core_step_us_median']:.0f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
