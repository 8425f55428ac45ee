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
  stay within +-1 deg, overshoot in % of the step (a time never reached in the 4 s record: None);
- ``speed_steps``: airspeed steps up and back down around the reference airspeed (+5 and
  +9 m/s, the upper speed kept 2 m/s below the full-throttle level speed), each from 15 s of
  settled level flight: 10-90 % rise, t63 and t90 (first crossing of 63 / 90 % of the step),
  settle (last exit from the commanded airspeed +- 0.3 m/s), overshoot in % of the step, the
  largest |dV/dt| in the step's direction (0.5 s difference), the largest altitude deviation
  from the autopilot's altitude reference, and the fractions of the speed change (0 -> t90)
  flown at idle and at full throttle (the evidence that a rate is thrust- or drag-limited);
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

from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import G_MPS2, Envelope, load_airframe
from formation_bridge.sim import autopilot
from formation_bridge.sim.autopilot import Gains, Setpoints
from formation_bridge.sim.jsbsim_aircraft import EndLimits, InitialState, resolve_model
from formation_bridge.sim.twin import PilotedAircraft

ALTITUDE_M = 300.0
"""Test altitude above the origin (m)."""
PHYSICS_HZ = 120.0
AUTOPILOT_EVERY = 2
"""Autopilot at 60 Hz on 120 Hz physics, as in :class:`~formation_bridge.sim.twin.TwinSim`."""
OPEN_ENVELOPE = Envelope(stall_mps=1.0, airspeed_min_mps=1.5, airspeed_max_mps=200.0, roll_limit_deg=80.0,
                         load_factor_max=10.0, stall_margin=1.0, climb_rate_max_mps=4.0, sink_rate_max_mps=4.0)
"""No clamping during the explorations."""
NO_STALL_END = EndLimits(alpha_stall_rad=None, stall_mps=None)
TURN_BANKS_DEG = (20.0, 30.0, 45.0)
ROLL_STEP_DEG = 30.0
SPEED_STEPS_MPS = (5.0, 9.0)
"""Airspeed steps: reference -> reference + d -> reference (two independent flights each)."""
SPEED_STEP_HOLD_S = 15.0
"""Level flight at the start airspeed before a step (the throttle integrator settles)."""
SPEED_STEP_RECORD_S = 20.0
SPEED_SETTLE_BAND_MPS = 0.3
SPEED_RATE_WINDOW_S = 0.5
"""Difference window of the reported largest |dV/dt|."""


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


def _first_crossing_s(t_s: np.ndarray, frac: np.ndarray, level: float) -> float:
    """Time of the first sample with frac >= level; inf if never."""
    hit = np.nonzero(frac >= level)[0]
    return float(t_s[hit[0]]) if len(hit) else math.inf


def step_metrics(t_s: np.ndarray, y: np.ndarray, target: float, band: float,
                 crossings: tuple[float, ...] = ()) -> dict[str, float]:
    """Rise (10-90 %), settle (last exit from target +- band) and overshoot (%) of a step 0 -> target.

    ``target`` may be negative (a step down). ``crossings``: fractions of the step whose first
    crossing times are added as ``t<percent>_s`` (e.g. 0.63 -> ``t63_s``). A fraction never
    reached gives inf.
    """
    frac = y / target
    rise = _first_crossing_s(t_s, frac, 0.9) - _first_crossing_s(t_s, frac, 0.1)
    outside = np.nonzero(np.abs(y - target) > band)[0]
    settle = float(t_s[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t_s) else (
        math.inf if len(outside) else 0.0)
    out = {"rise_s": round(rise, 3) if math.isfinite(rise) else math.inf, "settle_s": round(settle, 3),
           "overshoot_pct": round(max(0.0, float((np.max(frac) - 1.0) * 100.0)), 2)}
    for level in crossings:
        out[f"t{round(level * 100)}_s"] = round(_first_crossing_s(t_s, frac, level), 3)
    return out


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


def roll_step(model: str | Path | None, gains: Gains, airspeed_mps: float) -> dict[str, float | None]:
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
    return finite_or_none(step_metrics(t, phi, ROLL_STEP_DEG, 1.0))


def speed_step(model: str | Path | None, gains: Gains, from_mps: float, to_mps: float,
               hold_s: float = SPEED_STEP_HOLD_S, record_s: float = SPEED_STEP_RECORD_S) -> dict[str, Any]:
    """Airspeed step from_mps -> to_mps in level, wings-level flight (altitude held by pitch).

    Rise / t63 / t90 / settle / overshoot from :func:`step_metrics` on V - from_mps; the
    largest |dV/dt| in the step's direction over :data:`SPEED_RATE_WINDOW_S`; the largest
    altitude deviation from the autopilot's altitude reference; the fractions of 0 -> t90
    (the whole record if t90 is never reached) at idle and at full throttle. A time never
    reached within ``record_s`` is None.
    """
    pa = _pilot(model, gains)
    _start(pa, from_mps)
    pa.fly(Setpoints(0.0, from_mps, None), _steps(hold_s))
    h_ref = pa.ap_state.altitude_ref_m if pa.ap_state else 0.0
    n = _steps(record_s)
    v, h, thr = np.empty(n), np.empty(n), np.empty(n)
    sp = Setpoints(0.0, to_mps, None)
    for i in range(n):
        pa.fly(sp)
        m = pa.aircraft.measure()
        v[i], h[i], thr[i] = m.airspeed_mps, m.altitude_m, pa.last_cmds.throttle
    out: dict[str, Any] = {"from_mps": from_mps, "to_mps": to_mps}
    if pa.ended:
        return out | {"ended": pa.aircraft.end_reason}
    t = np.arange(1, n + 1) / PHYSICS_HZ
    step = to_mps - from_mps
    out |= step_metrics(t, v - from_mps, step, SPEED_SETTLE_BAND_MPS, crossings=(0.63, 0.9))
    w = _steps(SPEED_RATE_WINDOW_S)
    rate = (v[w:] - v[:-w]) / (w / PHYSICS_HZ) * math.copysign(1.0, step)
    k = n if not math.isfinite(out["t90_s"]) else int(np.searchsorted(t, out["t90_s"])) + 1
    out |= {"max_rate_mps2": round(float(np.max(rate)), 3),
            "altitude_dev_m": round(float(np.max(np.abs(h - h_ref))), 3),
            "idle_throttle_frac": round(float(np.mean(thr[:k] <= 1e-9)), 3),
            "full_throttle_frac": round(float(np.mean(thr[:k] >= 1.0 - 1e-9)), 3)}
    return finite_or_none(out)


def finite_or_none(record: dict[str, Any]) -> dict[str, Any]:
    """A step record with its never-reached / never-settled times (inf) as None: JSON null, since
    the CLI writes ``aircraft --json`` with allow_nan=False."""
    return {key: None if isinstance(x, float) and not math.isfinite(x) else x for key, x in record.items()}


def speed_steps(model: str | Path | None, gains: Gains, reference_mps: float,
                level_max_mps: float) -> list[dict[str, Any]]:
    """Steps reference -> reference + d -> reference for d in :data:`SPEED_STEPS_MPS` (the upper
    speed at most ``level_max_mps`` - 2; a pair is dropped if that leaves less than 1 m/s)."""
    out = []
    for d in SPEED_STEPS_MPS:
        upper = min(reference_mps + d, math.floor(level_max_mps) - 2.0)
        if upper - reference_mps < 1.0 or (out and upper <= out[-1]["from_mps"]):
            continue
        out += [speed_step(model, gains, reference_mps, upper), speed_step(model, gains, upper, reference_mps)]
    return out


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
    from formation_bridge.sim.jsbsim_aircraft import euler_to_dcm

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
        frame = load_airframe(spec.model_dir) if (spec.model_dir / "airframe.yaml").is_file() else None
    except InputError:
        frame = None
    declared = frame.envelope if frame is not None else None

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
        "level_min_mps": level_min if math.isfinite(level_min) else None,  # None: no level trim found
        "level_max_mps": round(level_max, 3),
        "roll_step": roll_step(model, gains, reference_airspeed_mps),
        "speed_steps": speed_steps(model, gains, reference_airspeed_mps, level_max),
        "turns": turns,
        "cl_max": round(stall["cl_max"], 4),
        "alpha_stall_deg": round(stall["alpha_stall_deg"], 2),
        "reference_airspeed_mps": reference_airspeed_mps,
        "trim": trims,
        "bank_limit_deg": bank_limits,
    }
    if declared is not None:
        result["declared_envelope"] = dataclasses.asdict(declared)
    if frame is not None:
        result["declared_response"] = dataclasses.asdict(frame.response)
    return result


def format_report(report: dict[str, Any]) -> str:
    """The human-readable table of a :func:`check_aircraft` report (the CLI prints it on stderr)."""
    rs = report["roll_step"]
    lines = [
        f"aircraft {report['aircraft']}: stall {report['stall_mps']:.1f} m/s (CL_max {report['cl_max']:.2f} at "
        f"alpha {report['alpha_stall_deg']:.1f} deg), level flight {_level_range(report)}",
        f"roll step at {report['reference_airspeed_mps']:.0f} m/s: rise {_secs(rs['rise_s']).strip()}, settle "
        f"(+-1 deg) {_secs(rs['settle_s']).strip()}, overshoot {rs['overshoot_pct']:.1f} %   "
        "[target: settle <= 2 s, overshoot <= 15 %]",
        *_speed_step_lines(report),
        "bank limit per airspeed: " + ", ".join(f"{b['airspeed_mps']:.0f} m/s {b['bank_limit_deg']:.0f} deg"
                                                for b in report["bank_limit_deg"]),
        "steady turns            airspeed  bank   radius err  altitude dev  sideslip   [targets: 2 %, 1 m]",
    ]
    for t in report["turns"]:
        lines.append(f"                        {t['airspeed_mps']:5.1f}    {t['roll_deg']:5.1f}   "
                     f"{t['radius_error_pct']:+6.2f} %    {t['altitude_dev_m']:6.2f} m     "
                     f"{t['sideslip_deg']:5.2f} deg")
    return "\n".join(lines)


def _secs(x: float | None) -> str:
    """A time of the report, "--" where it is None (never reached, never settled)."""
    return "  --   " if x is None else f"{x:5.2f} s"


def _level_range(report: dict[str, Any]) -> str:
    """The level-flight speeds; no slowest one where no trim held (``level_min_mps`` None)."""
    top = f"{report['level_max_mps']:.1f} m/s"
    low = report["level_min_mps"]
    return f"up to {top} (no steady level trim found)" if low is None else f"{low:.1f}-{top}"


def _speed_step_lines(report: dict[str, Any]) -> list[str]:
    steps = report.get("speed_steps", [])
    if not steps:
        return []
    lines = [f"airspeed steps         rise 10-90  t63      t90      settle +-{SPEED_SETTLE_BAND_MPS:g}  overshoot  "
             "|dV/dt| max   alt dev   at idle/full throttle (0-t90)"]
    for s in steps:
        head = f"  {s['from_mps']:4.1f} -> {s['to_mps']:4.1f} m/s   "
        if "ended" in s:
            lines.append(head + f"ended: {s['ended']}")
            continue
        up = s["to_mps"] > s["from_mps"]
        sat = f"full {s['full_throttle_frac'] * 100:3.0f} %" if up else f"idle {s['idle_throttle_frac'] * 100:3.0f} %"
        lines.append(head + f"{_secs(s['rise_s'])}     {_secs(s['t63_s'])}  {_secs(s['t90_s'])}  "
                     f"{_secs(s['settle_s'])}       {s['overshoot_pct']:5.1f} %    "
                     f"{'+' if up else '-'}{s['max_rate_mps2']:.2f} m/s^2  {s['altitude_dev_m']:5.2f} m    {sat}")
    resp = report.get("declared_response")
    if resp:
        lines.append("  [kinematic model (airframe.yaml response): one symmetric lag, "
                     f"tau {resp['airspeed_tau_s']:.2f} s, |dV/dt| <= {resp['accel_max_mps2']:.2f} m/s^2]")
    return lines
