"""The inner-loop autopilot as a pure function: signs, clamps, anti-windup, config."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation_bridge.config import from_dict
from formation_bridge.errors import InputError
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.sim.autopilot import (
    AutopilotState,
    Gains,
    Setpoints,
    bank_limit_rad,
    clamp_setpoints,
    initial_state,
    load_gains,
    update,
)
from formation_bridge.sim.jsbsim_aircraft import Measurements

ENV = load_airframe("aerosonde").envelope
G = Gains()


def _meas(**kw) -> Measurements:
    base = dict(phi_rad=0.0, theta_rad=0.1, p_rad_s=0.0, q_rad_s=0.0, r_rad_s=0.0, airspeed_mps=22.0,
                altitude_m=300.0, climb_rate_mps=0.0, ay_mps2=0.0)
    base.update(kw)
    return Measurements(**base)


def _state() -> AutopilotState:
    return AutopilotState(0.0, 0.1, 0.3, 0.0, 300.0)


def test_gains_load_from_yaml_and_reject_unknown_keys(tmp_path):
    g = load_gains("aerosonde")
    assert g.kp_roll > 0 and g.kd_pitch > 0
    with pytest.raises(InputError, match="kp_rol"):
        from_dict(Gains, {"kp_rol": 1.0}, source="x.yaml")
    with pytest.raises(InputError, match="kp_roll"):
        from_dict(Gains, {"kp_roll": -1.0}, source="x.yaml")


def test_scalar_bank_limit_matches_envelope():
    for v in np.linspace(10.0, 40.0, 31):
        assert bank_limit_rad(ENV, float(v)) == pytest.approx(ENV.bank_limit_rad(float(v)), abs=1e-12)


def test_setpoints_clamped_to_envelope():
    sp = clamp_setpoints(Setpoints(math.radians(80), 5.0, None, 50.0), ENV, 22.0)
    assert sp.airspeed_mps == ENV.airspeed_min_mps
    assert sp.roll_rad == pytest.approx(ENV.bank_limit_rad(22.0))
    assert sp.climb_rate_mps == ENV.climb_rate_max_mps
    sp = clamp_setpoints(Setpoints(-1.5, 99.0, None, -50.0), ENV, 18.0)
    assert sp.airspeed_mps == ENV.airspeed_max_mps
    assert sp.roll_rad == pytest.approx(-ENV.bank_limit_rad(18.0))
    assert sp.climb_rate_mps == -ENV.sink_rate_max_mps


def test_signs():
    dt = 1 / 60
    _, c = update(_state(), _meas(), Setpoints(0.3, 22.0, 300.0), G, ENV, dt)
    assert c.aileron > 0  # roll right wanted -> + aileron
    _, c2 = update(_state(), _meas(), Setpoints(0.0, 22.0, 310.0), G, ENV, dt)
    _, c0 = update(_state(), _meas(), Setpoints(0.0, 22.0, 300.0), G, ENV, dt)
    assert c2.elevator < c0.elevator  # climb wanted -> more nose-up (negative) elevator
    _, c3 = update(_state(), _meas(airspeed_mps=20.0), Setpoints(0.0, 22.0, 300.0), G, ENV, dt)
    assert c3.throttle > c0.throttle
    _, c4 = update(_state(), _meas(ay_mps2=0.5), Setpoints(0.0, 22.0, 300.0), G, ENV, dt)
    assert c4.rudder > c0.rudder  # slipping right (specific force +y) -> nose-left rudder
    _, c5 = update(_state(), _meas(p_rad_s=1.0), Setpoints(0.0, 22.0, 300.0), G, ENV, dt)
    assert c5.aileron < c0.aileron  # roll-rate damping
    for cmd in (c, c0, c2, c3, c4, c5):
        assert all(-1 <= x <= 1 for x in cmd[:3]) and 0 <= cmd.throttle <= 1


def test_throttle_anti_windup():
    st = _state()
    for _ in range(2000):  # far too slow for a long time: throttle saturates, integrator must not wind up
        st, c = update(st, _meas(airspeed_mps=10.0), Setpoints(0.0, 30.0, 300.0), G, ENV, 1 / 60)
    assert c.throttle == 1.0 and st.throttle_int <= 1.0
    st, c = update(st, _meas(airspeed_mps=30.5), Setpoints(0.0, 30.0, 300.0), G, ENV, 1 / 60)
    assert c.throttle < 1.0  # comes off the stop at once when the error changes sign


def test_altitude_reference_holds_or_follows_climb_rate():
    st = initial_state(_meas(altitude_m=250.0), G)
    assert st.altitude_ref_m == 250.0
    for _ in range(60):
        st, _ = update(st, _meas(altitude_m=250.0), Setpoints(0.0, 22.0, None, 2.0), G, ENV, 1 / 60)
    assert st.altitude_ref_m == pytest.approx(252.0)
    st2, _ = update(st, _meas(altitude_m=250.0), Setpoints(0.0, 22.0, None, None), G, ENV, 1 / 60)
    assert st2.altitude_ref_m == st.altitude_ref_m


def test_update_is_pure():
    st, m, sp = _state(), _meas(phi_rad=0.1, ay_mps2=0.2), Setpoints(0.2, 24.0, 305.0)
    assert update(st, m, sp, G, ENV, 1 / 60) == update(st, m, sp, G, ENV, 1 / 60)


def test_autopilot_does_not_import_jsbsim():
    import subprocess
    import sys

    code = "import sys, formation_bridge.sim.autopilot; sys.exit('jsbsim' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
