"""The autopilot's own limits (companion/autopilot_limits.py) and what the bridge does with them:
the intersection with our airframe's, each limit's source, the refusal's cause, and the law's
airspeed lead sized for an autopilot with TECS."""

import math

import numpy as np

from formation_bridge.companion import codec as mc
from formation_bridge.companion.autopilot_limits import AIRFRAME, REQUESTED_PARAMS, flight_limits, speed_refusal
from formation_bridge.companion.bridge import (
    AUTOPILOT,
    TECS_AIRSPEED_LEAD,
    BaselineController,
    BridgeConfig,
    BridgeCore,
)
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.sensors import sensor_profile
from tests.test_bridge import ENV, run, wire

SITL = {"AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0, "ROLL_LIMIT_DEG": 65.0, "PTCH_LIM_MAX_DEG": 25.0,
        "PTCH_LIM_MIN_DEG": -20.0, "TECS_CLMB_MAX": 5.0, "TECS_SINK_MAX": 5.0, "TECS_SPDWEIGHT": 1.0}
"""What SITL's plane answers (its defaults)."""


def test_the_narrower_bound_wins_and_names_its_source():
    lim = flight_limits(ENV, SITL)
    assert lim.airspeed_max_mps.value == 30.0 and lim.airspeed_max_mps.source == "AIRSPEED_MAX"
    assert lim.airspeed_min_mps.value == ENV.airspeed_min_mps and lim.airspeed_min_mps.source == AIRFRAME
    assert lim.roll_limit_deg.source == AIRFRAME  # 65 is wider than our 45
    assert lim.pitch_min_deg.value == -20.0 and lim.pitch_min_deg.source == "PTCH_LIM_MIN_DEG"
    assert lim.tecs_speed_weight is not None and lim.tecs_speed_weight.value == 1.0
    # the 4.4 names, centi-degrees
    old = flight_limits(ENV, {"ARSPD_FBW_MAX": 28.0, "LIM_ROLL_CD": 3500.0})
    assert old.airspeed_max_mps.value == 28.0 and old.airspeed_max_mps.source == "ARSPD_FBW_MAX"
    assert math.isclose(old.roll_limit_deg.value, 35.0) and old.roll_limit_deg.source == "LIM_ROLL_CD"
    # a range that does not overlap ours keeps ours; no TECS: no weight
    apart = flight_limits(ENV, {"AIRSPEED_MAX": 12.0})
    assert apart.airspeed_max_mps.source == AIRFRAME and apart.tecs_speed_weight is None


def test_a_refused_speed_names_its_cause():
    assert speed_refusal(31.0, SITL) == "airspeed 31.0 outside AIRSPEED_MIN..AIRSPEED_MAX 10..30"
    assert speed_refusal(25.0, SITL) == ""  # inside: the mode is the cause
    assert speed_refusal(31.0, {}) == ""  # never reported: not known to be the value


def _core(gains=None, given=False):
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), law_gains=gains or GuidanceGains(),
                       law_gains_given=given)
    return BridgeCore(cfg, BaselineController(ENV, cfg.r_d_m, cfg.eta_l_d_rad, cfg.xi_f_d_rad, gains=gains))


def _answer(core, params):
    for name, value in params.items():
        core.on_message(AUTOPILOT, wire(mc.param_value(name, value), 1, 1))


def test_the_bridge_asks_and_flies_inside_the_answer():
    core = _core()
    out = run(core, 0, 20)
    asked = {mc.decode_param_request_read(m) for m in out if m.get_type() == "PARAM_REQUEST_READ"}
    assert asked == set(REQUESTED_PARAMS)
    assert not [m for m in out if m.get_type() == "SET_ATTITUDE_TARGET"]  # nothing before the limits
    _answer(core, SITL)
    assert core.limits_settled and core.limits.airspeed_max_mps.source == "AIRSPEED_MAX"
    assert core.controller.airspeed_range == (ENV.airspeed_min_mps, 30.0)
    out = run(core, 20, 200)
    speeds = [m.param2 for m in out
              if m.get_type() == "COMMAND_INT" and m.command == mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED]
    assert speeds and max(speeds) <= 30.0


def test_an_autopilot_with_tecs_gets_the_lead_sized_for_it():
    """TECS shapes its own speed demand: the law's default lead (sized for an airspeed that lags its
    command) is set to TECS_AIRSPEED_LEAD, and said so; a lead the user chose stays."""
    core = _core()
    assert core.controller.law.gains.airspeed_lead == GuidanceGains().airspeed_lead != TECS_AIRSPEED_LEAD
    run(core, 0, 20)
    _answer(core, SITL)
    assert core.controller.law.gains.airspeed_lead == TECS_AIRSPEED_LEAD
    assert any("airspeed lead" in e for _, e in core.events)
    assert core.config_record()["law_gains"]["airspeed_lead"] == TECS_AIRSPEED_LEAD
    chosen = GuidanceGains(airspeed_lead=2.0)
    core = _core(chosen, given=True)
    run(core, 0, 20)
    _answer(core, SITL)
    assert core.controller.law.gains.airspeed_lead == 2.0
    # no TECS (no TECS_SPDWEIGHT answered): the default lead stays
    core = _core()
    run(core, 0, 20)
    _answer(core, {k: v for k, v in SITL.items() if k != "TECS_SPDWEIGHT"})
    assert core.limits_settled and core.controller.law.gains.airspeed_lead == GuidanceGains().airspeed_lead


def test_the_airspeed_command_to_tecs_goes_through_a_low_pass():
    """A command dithering +-0.25 m/s every 0.3 s (the estimate's noise) reaches TECS as a few
    changes, not one each time it crosses the dead-band; the guard's brake is not delayed; an
    autopilot without TECS gets the command as it is."""
    core = _core()
    run(core, 0, 20)
    _answer(core, SITL)
    sent = []
    for k in range(400):  # 20 s at 20 Hz
        core.t_s = 0.05 * k
        raw = 25.0 + (0.25 if (k // 6) % 2 else -0.25)
        sent.append(core._tecs_airspeed_mps(raw, guarded=False))
    tail = np.array(sent[100:])
    assert np.ptp(tail) < 0.2  # under the 0.2 m/s dead-band: the speed demand is left alone
    assert abs(tail.mean() - 25.0) < 0.05
    assert core._tecs_airspeed_mps(20.0, guarded=True) == 20.0  # braking inside the guard: at once
    # a step is followed as 1 - exp(-t / tecs_airspeed_tau_s)
    core._tecs_airspeed = None
    core.t_s = 100.0
    core._tecs_airspeed_mps(24.0, guarded=False)
    for k in range(1, 21):
        core.t_s = 100.0 + 0.05 * k
        v = core._tecs_airspeed_mps(26.0, guarded=False)
    assert abs(v - (24.0 + 2.0 * (1 - math.exp(-1.0 / core.cfg.tecs_airspeed_tau_s)))) < 1e-9


def test_a_residual_policy_s_base_law_gets_the_tecs_lead_too():
    """policies/default corrects the law: against TECS its base law (and the guard's, the same law)
    flies the lead sized for TECS."""
    from formation_bridge import paths
    from formation_bridge.companion.bridge import PolicyController
    from formation_bridge.control.policy import load_policy

    policy = load_policy(paths.policies_dir() / "default")
    assert policy.base != "none" and policy.base_gains.airspeed_lead != TECS_AIRSPEED_LEAD
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), law_gains=policy.base_gains)
    core = BridgeCore(cfg, PolicyController(policy))
    run(core, 0, 20)
    _answer(core, SITL)
    assert policy.base_gains.airspeed_lead == TECS_AIRSPEED_LEAD
    assert core._guard.law.gains.airspeed_lead == TECS_AIRSPEED_LEAD
    assert any("base law's airspeed lead" in e for _, e in core.events)
