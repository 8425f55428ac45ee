"""The leader's intent on the wire: the codec's NAMED_VALUE_FLOATs, the bridge's use and staleness."""

import math

import numpy as np
import pytest

from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import LEADER, BridgeConfig, BridgeCore, MPCController
from formation_bridge.control.observations import intent_in_force
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.sensors import sensor_profile
from tests.test_bridge import ENV, run, wire

AIRFRAME = load_airframe("aerosonde")


def _raw(name: str, value: float, ms: int = 1000):
    """A NAMED_VALUE_FLOAT as a leader could send it, unchecked (NaN and all)."""
    return wire(mc.mavlink.MAVLink_named_value_float_message(ms, name.encode("ascii"), value), 2, 1)


def test_intent_round_trips_through_real_parsing():
    msgs = [wire(m, 2, 1) for m in mc.intent_messages(12.345, 7.5, math.radians(-21.0), 26.0, -1.5)]
    parts = [mc.decode_intent_value(m) for m in msgs]
    assert [p[1] for p in parts] == list(mc.INTENT_NAMES) and {p[0] for p in parts} == {12345}
    values = dict((p[1], p[2]) for p in parts)
    assert values[mc.INTENT_T_NEXT] == pytest.approx(7.5)
    assert values[mc.INTENT_ROLL] == pytest.approx(math.radians(-21.0), abs=1e-6)
    assert values[mc.INTENT_AIRSPEED] == pytest.approx(26.0) and values[mc.INTENT_CLIMB] == pytest.approx(-1.5)


@pytest.mark.parametrize("name, value", [(mc.INTENT_T_NEXT, math.nan), (mc.INTENT_T_NEXT, -1.0),
                                         (mc.INTENT_ROLL, 120.0), (mc.INTENT_ROLL, math.inf),
                                         (mc.INTENT_AIRSPEED, 0.0), (mc.INTENT_AIRSPEED, 400.0),
                                         (mc.INTENT_CLIMB, -80.0), ("FB_OTHER", 1.0)])
def test_bad_intent_values_are_refused(name, value):
    assert mc.decode_intent_value(_raw(name, value)) is None


def test_non_finite_intent_is_never_encoded():
    with pytest.raises(mc.NonFiniteFieldError):
        mc.intent_messages(1.0, math.nan, 0.0, 24.0, 0.0)


def _mpc_core():
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), params_timeout_s=0.0,
                       response=AIRFRAME.response)
    return BridgeCore(cfg, MPCController(ENV, AIRFRAME.response, cfg.r_d_m, cfg.eta_l_d_rad, cfg.xi_f_d_rad, 20.0))


def _spy(core):
    """Record, per tick, whether the MPC saw an intent in force."""
    seen = []
    act = core.controller.mpc.act

    def recording(o):
        seen.append(bool(intent_in_force(o, core.controller.mpc.config.intent_max_age_s)[0]))
        return act(o)

    core.controller.mpc.act = recording
    return seen


def _broadcast_intent(core, k):
    """The leader's intent at step k's time (every 10th step: 2 Hz), a turn in 4 s."""
    if k % 10 == 0:
        for m in mc.intent_messages(0.05 * k, 4.0, math.radians(20.0), 24.0, 0.0):
            core.on_message(LEADER, wire(m, 2, 1))


def test_the_bridge_flies_the_intent_and_degrades_to_causal_when_it_stops():
    core = _mpc_core()
    seen = _spy(core)
    for k in range(0, 60):  # 3 s with the intent at 2 Hz
        _broadcast_intent(core, k)
        run(core, k, k + 1)
    assert core.commanding and core.stats["intents"] == 6 and core.stats["intent_refused"] == 0
    n = len(seen)
    assert n > 30 and all(seen[10:])
    run(core, 60, 160)  # the intent stops; the rest of the broadcast goes on
    assert core.commanding and core.reason == ""
    assert seen[-1] is False and seen.index(False, n) - n <= 2 / 0.05 + 1  # absent once older than 2 s
    assert core.stats["controller_errors"] == 0 and core.controller.mpc.fallbacks == 0
    summary = core.summary()
    assert summary["mpc"]["solves"] == len(seen) and summary["mpc"]["fallbacks"] == 0


def test_an_incomplete_or_refused_intent_is_not_used():
    core = _mpc_core()
    seen = _spy(core)
    for k in range(0, 40):
        if k % 10 == 0:  # three of the four parts, then a refused roll in place of the fourth
            msgs = mc.intent_messages(0.05 * k, 4.0, math.radians(20.0), 24.0, 0.0)
            for m in msgs[:3]:
                core.on_message(LEADER, wire(m, 2, 1))
            core.on_message(LEADER, _raw(mc.INTENT_ROLL, np.nan, int(round(50 * k))))
        run(core, k, k + 1)
    assert core.leader_intent is None and core.stats["intents"] == 0 and core.stats["intent_refused"] == 4
    assert seen and not any(seen)


def test_a_policy_that_reads_the_intent_gets_it_in_the_bridge_and_zeros_once_it_stops(tmp_path):
    from policy_helpers import tiny_policy

    from formation_bridge.companion.bridge import PolicyController
    from formation_bridge.control.policy import load_policy

    intent = ("intent_soon", "intent_droll", "intent_dV", "intent_dclimb")
    policy = load_policy(tiny_policy(tmp_path / "p", extra_features=intent))
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), params_timeout_s=0.0,
                       response=AIRFRAME.response)
    core = BridgeCore(cfg, PolicyController(policy))
    seen = []
    act = core.controller.act

    def recording(obs, inputs):
        seen.append(np.array(obs[0, 5:], dtype=float))
        return act(obs, inputs)

    core.controller.act = recording
    for k in range(0, 60):  # 3 s with the intent at 2 Hz: a 20 deg bank at 24 m/s in 4 s
        _broadcast_intent(core, k)
        run(core, k, k + 1)
    assert core.commanding and core.stats["intents"] == 6
    n = len(seen)
    after = np.array(seen[10:])
    assert n > 30 and (after[:, 0] >= 0.6).all()  # the segment starts within 4 s of each broadcast
    np.testing.assert_allclose(after[:, 1], 20.0 / 45.0, rtol=1e-5)  # a 20 deg bank from the leader's wings level
    run(core, 60, 160)  # the intent stops: older than 2 s, it reads as no change coming
    assert core.commanding and np.array_equal(np.array(seen[-10:]), np.zeros((10, 4)))


def test_eval_no_intent_turns_the_leaders_broadcast_off_for_a_policy_that_reads_it(tmp_path):
    import json
    import subprocess
    import sys

    import yaml
    from policy_helpers import tiny_policy

    from formation_bridge.scenarios import scenario_path

    policy = tiny_policy(tmp_path / "p", extra_features=("intent_soon", "intent_droll", "intent_dV",
                                                         "intent_dclimb"))
    doc = yaml.safe_load(scenario_path("figure8").read_text())
    doc.update(duration_s=30, settle_by_s=20, steady_window_s=10)
    short = tmp_path / "short_figure8.yaml"
    short.write_text(yaml.safe_dump(doc))

    def evaluate(*extra):
        proc = subprocess.run([sys.executable, "-m", "formation_bridge", "eval", "--policy", str(policy), "--scenario",
                               str(short), "--episodes", "1", "--json", *extra], capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr
        return json.loads(proc.stdout)

    with_intent, without = evaluate(), evaluate("--no-intent")
    assert without["policy"].endswith("(no intent)") and not with_intent["policy"].endswith("(no intent)")
    # the same worlds; only the intent inputs differ, and the random actor's commands with them
    assert with_intent["overall"]["range_rms_m"] != without["overall"]["range_rms_m"]
