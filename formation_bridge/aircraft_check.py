"""``formation-bridge aircraft``: measure an airframe's envelope and its autopilot's response.

:func:`check_aircraft` flies the JSBSim model behind the inner-loop autopilot and returns the
SPEC's ``aircraft --json`` object (plus extra keys):

- ``stall_mps``: 1-g stall speed sqrt(2 m g / (rho S CL_max)), with CL_max measured in a
  slow idle-power deceleration at constant altitude (CL = lift / (qbar S) from JSBSim's
  aerodynamic force);
- ``level_min_mps`` / ``level_max_mps``: slowest airspeed at which the autopilot holds
  steady level flight (altitude within 1 m, airspeed within 0.3 m/s, alpha below the stall
  angle, throttle unsaturated), and the steady level airspeed at full throttle;
- ``trim``: alpha, pitch, elevator and throttle in steady level flight per airspeed;
- ``bank_limit_deg``: per airspeed, the largest bank (5 deg steps) at which a level turn is
  held (altitude within 2 m, airspeed within 1 m/s, alpha below stall, throttle unsaturated);
- ``roll_step``: 0 -> 30 deg roll step at the reference airspeed: 10-90 % rise time, time to
  stay within +-1 deg, overshoot in % of the step;
- ``turns``: steady coordinated turns at 20, 30 and 45 deg at two airspeeds: radius of a
  least-squares circle through one revolution of the ground track against V^2 / (g tan phi)
  with the measured mean airspeed and bank, the largest altitude deviation over that
  revolution, the mean |sideslip|.

The explorations fly with a wide-open envelope (the check must not be limited by the very
envelope it measures) and end only on NaN or ground contact. Deterministic: fresh JSBSim
instances, no randomness.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from formation_bridge import autopilot
from formation_bridge.airframe import G_MPS2, Envelope, load_airframe
from formation_bridge.autopilot import Gains, Setpoints
from formation_bridge.errors import InputError
from formation_bridge.sim import EndLimits, InitialState, resolve_model
from formation_bridge.twin import PilotedAircraft

ALTITUDE_M = 300.0
"""Test altitude above the origin (m)."""
PHYSICS_HZ = 120.0
AUTOPILOT_EVERY = 2
"""Autopilot at 60 Hz on 120 Hz physics, as in :class:`~formation_bridge.twin.TwinSim`."""
OPEN_ENVELOPE = Envelope(stall_mps=1.0, airspeed_min_mps=1.5, airspeed_max_mps=200.0, roll_limit_deg=80.0,
                         load_factor_max=10.0, stall_margin=1.0, climb_rate_max_mps=4.0, sink_rate_max_mps=4.0)
"""No clamping during the explorations."""
NO_STALL_END = EndLimits(alpha_stall_rad=None, stall_mps=None)
TURN_BANKS_DEG = (20.0, 30.0, 45.0)
ROLL_STEP_DEG = 30.0


def _pilot(model: str | Path | None, gains: Gains) -> PilotedAircraft:
    return PilotedAircraft(model, dt_s=1.0 / PHYSICS_HZ, envelope=OPEN_ENVELOPE, gains=gains, limits=NO_STALL_END,
                           autopilot_every=AUTOPILOT_EVERY)


def _steps(seconds: float) -> int:
    return int(round(seconds * PHYSICS_HZ))


def _start(pa: PilotedAircraft, airspeed_mps: float, alpha_rad: float = 0.05) -> None:
    pa.reset(InitialState((0.0, 0.0, -ALTITUDE_M), airspeed_mps, 0.0, 0.0, 0.0, alpha_rad))


def fit_circle(xy: np.ndarray) -> tuple[float, float, float]:
    """Least-squares (Kasa) circle through points xy (n, 2): (centre x, centre y, radius)."""
    x, y = xy[:, 0], xy[:, 1]
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    b = x * x + y * y
    (cx, cy, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(cx), float(cy), float(math.sqrt(c + cx * cx + cy * cy))


def step_metrics(t_s: np.ndarray, y: np.ndarray, target: float, band: float) -> dict[str, float]:
    """Rise (10-90 %), settle (last exit from target +- band) and overshoot (%) of a step 0 -> target."""
    frac = y / target
    i10 = int(np.argmax(frac >= 0.1))
    i90 = int(np.argmax(frac >= 0.9))
    outside = np.nonzero(np.abs(y - target) > band)[0]
    settle = float(t_s[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t_s) else (
        math.inf if len(outside) else 0.0)
    return {"rise_s": round(float(t_s[i90] - t_s[i10]), 3), "settle_s": round(settle, 3),
            "overshoot_pct": round(max(0.0, float((np.max(frac) - 1.0) * 100.0)), 2)}


def trim_point(model: str | Path | None, gains: Gains, airspeed_mps: float,
               alpha_stall_rad: float, settle_s: float = 15.0) -> dict[str, Any]:
    """Steady level flight at one airspeed: trim values and whether it holds."""
    pa = _pilot(model, gains)
    _start(pa, airspeed_mps)
    sp = Setpoints(0.0, airspeed_mps, None)
    pa.fly(sp, _steps(settle_s - 3.0))
    h_ref = pa.ap_state.altitude_ref_m if pa.ap_state else 0.0
    h, v, alpha, thr = [], [], [], []
    for _ in range(_steps(3.0)):
        if not pa.fly(sp):
            break
        m = pa.aircraft.measure()
        h.append(m.altitude_m)
        v.append(m.airspeed_mps)
        alpha.append(pa.aircraft.get("aero/alpha-rad"))
        thr.append(pa.last_cmds.throttle)
    if pa.ended or not h:
        return {"airspeed_mps": airspeed_mps, "ok": False, "reason": pa.aircraft.end_reason}
    s = pa.state()
    ok = (max(abs(x - h_ref) for x in h) <= 1.0 and max(abs(x - airspeed_mps) for x in v) <= 0.3
          and max(alpha) < alpha_stall_rad and max(thr) < 0.999)
    return {"airspeed_mps": airspeed_mps, "ok": bool(ok), "alpha_deg": round(math.degrees(s.alpha_rad), 2),
            "theta_deg": round(math.degrees(s.theta_rad), 2), "elevator": round(pa.last_cmds.elevator, 4),
            "throttle": round(pa.last_cmds.throttle, 4)}


def measure_stall(model: str | Path | None, gains: Gains) -> dict[str, float]:
    """Idle-power deceleration at constant altitude until lift falls: CL_max and the 1-g stall speed."""
    pa = _pilot(model, dataclasses.replace(gains, theta_max_rad=0.8))
    _start(pa, 22.0)
    pa.fly(Setpoints(0.0, 22.0, None), _steps(5.0))
    sp = Setpoints(0.0, 1.5, None)  # throttle goes to idle; the altitude hold raises alpha
    best_cl, best_alpha, best_v = -math.inf, 0.0, 0.0
    for _ in range(_steps(60.0)):
        if not pa.fly(sp):
            break
        cl = pa.aircraft.lift_coefficient()
        alpha = pa.aircraft.get("aero/alpha-rad")
        if cl > best_cl:
            best_cl, best_alpha, best_v = cl, alpha, pa.aircraft.measure().airspeed_mps
        elif cl < 0.9 * best_cl or alpha > best_alpha + math.radians(10):
            break
    ac = pa.aircraft
    stall = math.sqrt(2.0 * ac.mass_kg() * G_MPS2 / (ac.air_density_kg_m3() * ac.wing_area_m2() * best_cl))
    return {"stall_mps": stall, "cl_max": best_cl, "alpha_stall_deg": math.degrees(best_alpha),
            "airspeed_at_cl_max_mps": best_v}


def measure_level_max(model: str | Path | None, gains: Gains, duration_s: float = 60.0) -> float:
    """Steady level airspeed at full throttle (m/s)."""
    pa = _pilot(model, gains)
    _start(pa, 28.0)
    pa.fly(Setpoints(0.0, 199.0, None), _steps(duration_s))
    return pa.aircraft.measure().airspeed_mps


def level_turn_holds(model: str | Path | None, gains: Gains, airspeed_mps: float, bank_rad: float,
                     alpha_stall_rad: float) -> bool:
    """Whether a level coordinated turn at this airspeed and bank is held for 8 s."""
    pa = _pilot(model, gains)
    _start(pa, airspeed_mps)
    pa.fly(Setpoints(0.0, airspeed_mps, None), _steps(4.0))
    h_ref = pa.ap_state.altitude_ref_m if pa.ap_state else 0.0
    sp = Setpoints(bank_rad, airspeed_mps, None)
    pa.fly(sp, _steps(4.0))
    for _ in range(_steps(4.0)):
        if not pa.fly(sp):
            return False
        m = pa.aircraft.measure()
        if (abs(m.altitude_m - h_ref) > 2.0 or abs(m.airspeed_mps - airspeed_mps) > 1.0
                or pa.aircraft.get("aero/alpha-rad") > alpha_stall_rad or pa.last_cmds.throttle >= 0.999):
            return False
    return True


def roll_step(model: str | Path | None, gains: Gains, airspeed_mps: float) -> dict[str, float]:
    pa = _pilot(model, gains)
    _start(pa, airspeed_mps)
    pa.fly(Setpoints(0.0, airspeed_mps, None), _steps(8.0))
    n = _steps(4.0)
    phi = np.empty(n)
    sp = Setpoints(math.radians(ROLL_STEP_DEG), airspeed_mps, None)
    for i in range(n):
        pa.fly(sp)
        phi[i] = math.degrees(pa.aircraft.measure().phi_rad)
    t = np.arange(1, n + 1) / PHYSICS_HZ
    return step_metrics(t, phi, ROLL_STEP_DEG, 1.0)


def steady_turn(model: str | Path | None, gains: Gains, airspeed_mps: float, bank_deg: float) -> dict[str, float]:
    """One revolution of a steady level turn, after 15 s of level flight, roll-in and 6 s to settle."""
    pa = _pilot(model, gains)
    _start(pa, airspeed_mps)
    pa.fly(Setpoints(0.0, airspeed_mps, None), _steps(15.0))
    h_ref = pa.ap_state.altitude_ref_m if pa.ap_state else 0.0
    sp = Setpoints(math.radians(bank_deg), airspeed_mps, None)
    entry = []
    for _ in range(_steps(6.0)):
        pa.fly(sp)
        entry.append(pa.aircraft.measure().altitude_m)
    radius_nominal = airspeed_mps**2 / (G_MPS2 * math.tan(math.radians(bank_deg)))
    n = _steps(2 * math.pi * radius_nominal / airspeed_mps)
    xy = np.empty((n, 2))
    v, phi, h, beta, mu = (np.empty(n) for _ in range(5))
    for i in range(n):
        pa.fly(sp)
        s = pa.state()
        xy[i] = s.position_ned_m[:2]
        v[i] = math.hypot(s.air_velocity_ned_mps[0], s.air_velocity_ned_mps[1])
        phi[i], h[i], beta[i] = s.phi_rad, s.altitude_m, s.beta_rad
        mu[i] = wind_axis_bank_rad(s.phi_rad, s.theta_rad, s.psi_rad, s.air_velocity_ned_mps)
    if pa.ended:
        return {"airspeed_mps": airspeed_mps, "roll_deg": bank_deg, "radius_error_pct": math.nan,
                "altitude_dev_m": math.nan, "sideslip_deg": math.nan, "ended": pa.aircraft.end_reason}
    _, _, radius = fit_circle(xy)
    v_mean, phi_mean = float(np.mean(v)), float(np.mean(phi))
    expected = v_mean**2 / (G_MPS2 * math.tan(phi_mean))
    expected_mu = v_mean**2 / (G_MPS2 * math.tan(float(np.mean(mu))))
    return {"airspeed_mps": round(float(np.mean(v)), 3), "roll_deg": round(math.degrees(phi_mean), 3),
            "radius_error_pct": round((radius - expected) / expected * 100.0, 3),
            "altitude_dev_m": round(float(np.max(np.abs(h - h_ref))), 3),
            "sideslip_deg": round(math.degrees(float(np.mean(np.abs(beta)))), 3),
            "radius_error_wind_bank_pct": round((radius - expected_mu) / expected_mu * 100.0, 3),
            "wind_bank_deg": round(math.degrees(float(np.mean(mu))), 3),
            "radius_m": round(radius, 2), "expected_radius_m": round(expected, 2),
            "entry_altitude_dev_m": round(float(np.max(np.abs(np.asarray(entry) - h_ref))), 3),
            "commanded_airspeed_mps": airspeed_mps, "commanded_roll_deg": bank_deg}


def wind_axis_bank_rad(phi_rad: float, theta_rad: float, psi_rad: float, air_velocity_ned_mps: np.ndarray) -> float:
    """Bank of the lift vector about the air-relative velocity (the wind-axis bank mu), rad.

    mu, not the Euler roll phi, is what tilts the lift: a level turn has R = V^2 / (g tan mu)
    exactly. At high angle of attack mu < phi: e.g. alpha = 12 deg at phi = 45 deg gives
    mu = 44.4 deg and a radius 2.2 % larger than V^2 / (g tan phi).
    """
    from formation_bridge.sim import euler_to_dcm

    c = euler_to_dcm(phi_rad, theta_rad, psi_rad)
    v = np.asarray(air_velocity_ned_mps, dtype=float)
    v = v / np.linalg.norm(v)
    z_body = c[2]  # body z axis in NED
    lift = -z_body - np.dot(-z_body, v) * v
    up = np.array([0.0, 0.0, -1.0])
    up = up - np.dot(up, v) * v
    lift /= np.linalg.norm(lift)
    up /= np.linalg.norm(up)
    return float(math.atan2(np.dot(np.cross(up, lift), v), np.dot(up, lift)))


def _grid(lo: float, hi: float, step: float) -> list[float]:
    return [round(x, 3) for x in np.arange(lo, hi + 1e-9, step)]


def check_aircraft(name_or_dir: str | Path | None = None, *, turn_airspeeds_mps: tuple[float, float] | None = None,
                   reference_airspeed_mps: float = 22.0) -> dict[str, Any]:
    """Measure the envelope and the autopilot's response; the SPEC's ``aircraft --json`` object.

    A bad name or directory raises :class:`InputError`.
    """
    spec = resolve_model(name_or_dir)  # InputError on a bad name/dir
    model: str | Path = spec.model_dir
    gains = autopilot.load_gains(spec.model_dir) if (spec.model_dir / "autopilot.yaml").is_file() else Gains()
    try:
        declared = load_airframe(spec.model_dir).envelope if (spec.model_dir / "airframe.yaml").is_file() else None
    except InputError:
        declared = None

    stall = measure_stall(model, gains)
    alpha_stall = math.radians(stall["alpha_stall_deg"])
    v_stall = stall["stall_mps"]
    level_max = measure_level_max(model, gains)

    trims = []
    level_min = math.nan
    for v in _grid(math.ceil(v_stall * 2) / 2, v_stall + 6.0, 0.5):
        tp = trim_point(model, gains, v, alpha_stall)
        if tp["ok"]:
            level_min = v
            break
    for v in _grid(math.ceil(level_min), math.floor(level_max), 2.0) if math.isfinite(level_min) else []:
        trims.append(trim_point(model, gains, float(v), alpha_stall))

    bank_limits = []
    for v in _grid(math.ceil(level_min), math.floor(level_max), 2.0) if math.isfinite(level_min) else []:
        best = 0.0
        for bank in range(5, 65, 5):
            if not level_turn_holds(model, gains, float(v), math.radians(bank), alpha_stall):
                break
            best = float(bank)
        bank_limits.append({"airspeed_mps": float(v), "bank_limit_deg": best})

    if turn_airspeeds_mps is None:
        turn_airspeeds_mps = (24.0, 30.0)
    turns = [steady_turn(model, gains, v, b) for v in turn_airspeeds_mps for b in TURN_BANKS_DEG]
    result: dict[str, Any] = {
        "aircraft": spec.name,
        "stall_mps": round(v_stall, 3),
        "level_min_mps": level_min,
        "level_max_mps": round(level_max, 3),
        "roll_step": roll_step(model, gains, reference_airspeed_mps),
        "turns": turns,
        "cl_max": round(stall["cl_max"], 4),
        "alpha_stall_deg": round(stall["alpha_stall_deg"], 2),
        "reference_airspeed_mps": reference_airspeed_mps,
        "trim": trims,
        "bank_limit_deg": bank_limits,
    }
    if declared is not None:
        result["declared_envelope"] = dataclasses.asdict(declared)
    return result


def format_report(report: dict[str, Any]) -> str:
    """The human-readable table of a :func:`check_aircraft` report (the CLI prints it on stderr)."""
    rs = report["roll_step"]
    lines = [
        f"aircraft {report['aircraft']}: stall {report['stall_mps']:.1f} m/s (CL_max {report['cl_max']:.2f} at "
        f"alpha {report['alpha_stall_deg']:.1f} deg), level flight {report['level_min_mps']:.1f}-"
        f"{report['level_max_mps']:.1f} m/s",
        f"roll step at {report['reference_airspeed_mps']:.0f} m/s: rise {rs['rise_s']:.2f} s, settle (+-1 deg) "
        f"{rs['settle_s']:.2f} s, overshoot {rs['overshoot_pct']:.1f} %   [target: settle <= 2 s, overshoot <= 15 %]",
        "bank limit per airspeed: " + ", ".join(f"{b['airspeed_mps']:.0f} m/s {b['bank_limit_deg']:.0f} deg"
                                                for b in report["bank_limit_deg"]),
        "steady turns            airspeed  bank   radius err  altitude dev  sideslip   [targets: 2 %, 1 m]",
    ]
    for t in report["turns"]:
        lines.append(f"                        {t['airspeed_mps']:5.1f}    {t['roll_deg']:5.1f}   "
                     f"{t['radius_error_pct']:+6.2f} %    {t['altitude_dev_m']:6.2f} m     "
                     f"{t['sideslip_deg']:5.2f} deg")
    return "\n".join(lines)
