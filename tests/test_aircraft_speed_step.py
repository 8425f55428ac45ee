"""Airspeed step response of the JSBSim twin (``formation-bridge aircraft``: ``speed_steps``).

The 6-DOF aircraft speeds up thrust-limited and slows down drag-limited at idle; the
deceleration must match JSBSim's own drag at that airspeed (an energy estimate independent
of the step's airspeed record).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from formation_bridge.sim.aircraft_check import (
    SPEED_SETTLE_BAND_MPS,
    _pilot,
    _speed_step_lines,
    _start,
    _steps,
    check_aircraft,
    format_report,
    speed_step,
    step_metrics,
)
from formation_bridge.sim.autopilot import Setpoints, SurfaceCmds, load_gains

LBF_N = 4.4482216152605
STEP_KEYS = {"from_mps", "to_mps", "rise_s", "t63_s", "t90_s", "settle_s", "overshoot_pct", "max_rate_mps2",
             "altitude_dev_m", "idle_throttle_frac", "full_throttle_frac"}


def _energy_rate_mps2(airspeed_mps: float, throttle: float) -> float:
    """dV/dt along the flight path right after the throttle is set to ``throttle`` in settled
    level flight at ``airspeed_mps``: (T cos(alpha) - D) / m - g sin(gamma), from JSBSim's
    own wind-axis drag, external (thrust) force and mass."""
    pa = _pilot(None, load_gains(None))
    _start(pa, airspeed_mps)
    pa.fly(Setpoints(0.0, airspeed_mps, None), _steps(15.0))
    ac = pa.aircraft
    assert ac.measure().airspeed_mps == pytest.approx(airspeed_mps, abs=0.1)
    ac.step(SurfaceCmds(*pa.last_cmds[:3], throttle))  # thrust follows the throttle at once (no motor lag)
    drag_n = ac.get("forces/fwx-aero-lbs") * LBF_N
    thrust_n = ac.get("forces/fbx-external-lbs") * LBF_N
    assert drag_n > 0.0
    s = ac.state()
    return (thrust_n * math.cos(s.alpha_rad) - drag_n) / ac.mass_kg() - 9.80665 * math.sin(s.gamma_rad)


@pytest.fixture(scope="module")
def steps_5():
    gains = load_gains(None)
    return speed_step(None, gains, 22.0, 27.0), speed_step(None, gains, 27.0, 22.0)


def test_speed_step_asymmetry(steps_5):
    up, down = steps_5
    assert STEP_KEYS <= set(up) and STEP_KEYS <= set(down)
    for s in (up, down):
        assert all(isinstance(s[k], float) and math.isfinite(s[k]) for k in STEP_KEYS), s
    # thrust-limited up, drag-limited down: the up-slope is several times the down-slope
    assert up["max_rate_mps2"] > 2.0 * down["max_rate_mps2"], (up, down)
    assert down["t63_s"] > 2.0 * up["t63_s"] and down["t90_s"] > 2.0 * up["t90_s"], (up, down)
    assert 0.4 < down["max_rate_mps2"] < 1.5 and 1.5 < up["max_rate_mps2"] < 4.0
    # 10-90 % rise, t63 and t90 are consistent
    for s in (up, down):
        assert 0.0 < s["t63_s"] < s["t90_s"] and s["rise_s"] < s["t90_s"]


def test_idle_deceleration_matches_jsbsim_drag(steps_5):
    up, down = steps_5
    idle = -_energy_rate_mps2(27.0, 0.0)  # T_idle = 0 for this thrust model: D / m
    full = _energy_rate_mps2(22.0, 1.0)
    assert down["max_rate_mps2"] == pytest.approx(idle, rel=0.25), (down, idle)
    assert up["max_rate_mps2"] == pytest.approx(full, rel=0.25), (up, full)


def test_speed_step_settles_and_saturates_throttle(steps_5):
    up, down = steps_5
    for s in (up, down):
        assert s["settle_s"] < 15.0, s  # inside +-0.3 m/s of the command for the rest of the 20 s record
        assert s["overshoot_pct"] < 20.0 and s["altitude_dev_m"] < 2.0, s
    # the down-step is flown at idle (a physical limit, not a gain choice)
    assert down["idle_throttle_frac"] > 0.8 and down["full_throttle_frac"] == 0.0, down
    assert up["full_throttle_frac"] > 0.4 and up["idle_throttle_frac"] == 0.0, up


def test_step_metrics_crossings_and_step_down():
    t = np.linspace(0.001, 8, 8000)
    for sign in (1.0, -1.0):
        m = step_metrics(t, sign * (1 - np.exp(-t)), sign, 0.02, crossings=(0.63, 0.9))
        assert m["t63_s"] == pytest.approx(-math.log(0.37), abs=0.01)
        assert m["t90_s"] == pytest.approx(math.log(10), abs=0.01)
        assert m["rise_s"] == pytest.approx(math.log(9), abs=0.01)
    m = step_metrics(t[:100], 1 - np.exp(-t[:100]), 1.0, 0.02, crossings=(0.9,))
    assert m["t90_s"] == math.inf and m["rise_s"] == math.inf


def test_unfinished_step_reports_null_not_inf():
    s = speed_step(None, load_gains(None), 31.0, 22.0, record_s=3.0)
    assert s["t90_s"] is None and s["settle_s"] is None
    assert s["idle_throttle_frac"] == 1.0  # over the whole record when t90 is not reached
    json.dumps(s, allow_nan=False)
    assert "--" in "\n".join(_speed_step_lines({"speed_steps": [s]}))


@pytest.mark.slow
def test_check_aircraft_reports_speed_steps():
    r = check_aircraft()
    steps = r["speed_steps"]
    assert [(s["from_mps"], s["to_mps"]) for s in steps] == [(22.0, 27.0), (27.0, 22.0), (22.0, 31.0), (31.0, 22.0)]
    for s in steps:
        assert set(s) == STEP_KEYS, s
        assert all(math.isfinite(s[k]) for k in STEP_KEYS), s
    json.dumps(steps, allow_nan=False)
    big_down = steps[3]
    assert big_down["max_rate_mps2"] == pytest.approx(-_energy_rate_mps2(31.0, 0.0), rel=0.25)
    assert r["declared_response"]["accel_max_mps2"] > 0
    text = format_report(r)
    assert "27.0 -> 22.0 m/s" in text and "-0.8" in text and f"+-{SPEED_SETTLE_BAND_MPS:g}" in text
