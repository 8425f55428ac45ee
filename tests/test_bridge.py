"""BridgeCore on synthetic message streams (no sockets): commands, filters, failsafes, NaN."""

import math

import numpy as np
import pytest

from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import (
    AUTOPILOT,
    LEADER,
    SENSOR,
    TELEMETRY_COLUMNS,
    BaselineController,
    BridgeConfig,
    BridgeCore,
    Controller,
)
from formation_bridge.control.guidance import GuidanceGains
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.sensors import sensor_profile

ENV = load_airframe("aerosonde").envelope
TX = {(1, 1): mc.new_mav(1, 1), (2, 1): mc.new_mav(2, 1), (1, 100): mc.new_mav(1, 100), (9, 1): mc.new_mav(9, 1)}
RX = mc.new_mav(1, 191)


def wire(msg, sysid, compid):
    """Through real encoding and parsing, so source ids are set as on a link."""
    return mc.parse(RX, mc.pack(msg, TX[(sysid, compid)]))[0]


def make_core(gains=None, **overrides):
    """A core flying the law; ``params_timeout_s`` 0 unless given: these synthetic autopilots answer no
    PARAM_REQUEST_READ, so the airframe's limits stand from the first tick
    (tests/test_autopilot_limits.py has the autopilot that answers)."""
    overrides.setdefault("params_timeout_s", 0.0)
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), **overrides)
    return BridgeCore(cfg, BaselineController(ENV, cfg.r_d_m, cfg.eta_l_d_rad, cfg.xi_f_d_rad, gains=gains))


def step(core, k, mode=mc.MODE_GUIDED, heartbeat=True, leader=True, fix=True, own_sysid=1, leader_attitude=()):
    """One 50 ms step of a steady formation: leader north at 24 m/s, follower 30 m behind-left
    (``leader_attitude``: the leader's ATTITUDE roll, pitch, yaw and body rates instead of zeros)."""
    t = 0.05 * k
    out = []
    if leader:
        out += core.on_message(LEADER, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 2, 1))
        out += core.on_message(LEADER, wire(mc.attitude(t, *(leader_attitude or (0.0, 0.0, 0.0))), 2, 1))
    if fix:
        out += core.on_message(SENSOR, wire(mc.landing_target_body_frd(t, 30.0, math.radians(45.0), 0.0), 1, 100))
    if heartbeat and k % 20 == 0:
        out += core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mode, True), own_sysid, 1))
    out += core.on_message(AUTOPILOT, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), own_sysid, 1))
    out += core.on_message(AUTOPILOT, wire(mc.attitude(t, 0.0, 0.0, 0.0), own_sysid, 1))
    return [m for _, m in out]


def kinds(msgs):
    return [m.get_type() for m in msgs]


def run(core, k0, k1, **kw):
    out = []
    for k in range(k0, k1):
        out += step(core, k, **kw)
    return out


def test_commands_in_guided_roll_only_and_speed_on_change():
    core = make_core()
    out = run(core, 0, 40)
    sat = [m for m in out if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(sat) > 30 and all(m.type_mask == 198 and m.target_system == 1 for m in sat)
    intervals = [m for m in out if m.get_type() == "COMMAND_LONG" and m.command == 511]
    assert {int(m.param1) for m in intervals} == {30, 74, 62, 1} and all(m.param2 >= 25000 for m in intervals)
    speeds = [m.param2 for m in out if m.get_type() == "COMMAND_INT" and m.command == 43000]
    assert speeds and len(speeds) < len(sat)  # on change only
    assert all(ENV.airspeed_min_mps <= v <= ENV.airspeed_max_mps for v in speeds)
    # near the set-point the baseline holds the leader's airspeed and flies straight
    assert speeds[-1] == pytest.approx(24.0, abs=1.0)
    assert abs(mc.decode_set_attitude_target(sat[-1]).roll_rad) < math.radians(5)
    assert core.t_s == pytest.approx(1.95)


def test_mode_change_stops_at_once_and_resumes():
    core = make_core()
    run(core, 0, 40)
    assert core.commanding
    # a LOITER heartbeat: no setpoint from the very next tick on
    core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mc.MODE_LOITER, True), 1, 1))
    assert not core.commanding
    out = run(core, 41, 80, mode=mc.MODE_LOITER)
    assert "SET_ATTITUDE_TARGET" not in kinds(out) and "COMMAND_INT" not in kinds(out)
    out = run(core, 80, 100)
    assert "SET_ATTITUDE_TARGET" in kinds(out)
    assert "COMMAND_INT" in kinds(out)  # speed re-sent after re-entering GUIDED


def test_heartbeat_timeout_stops_commanding():
    core = make_core()
    run(core, 0, 40)
    assert core.last_heartbeat_s == pytest.approx(0.95)  # the heartbeat before the t = 1.0 ATTITUDE
    run(core, 40, 78, heartbeat=False)  # t = 3.85: 2.9 s since the heartbeat, still commanding
    assert core.commanding
    out = run(core, 80, 130, heartbeat=False)
    assert "SET_ATTITUDE_TARGET" not in kinds(out) and "heartbeat" in core.reason


def test_leader_lost_stops_commanding():
    core = make_core()
    run(core, 0, 40)
    out = run(core, 40, 78, fix=False)  # fixes 1.85 s old: still commanding
    assert kinds(out)[-1] == "SET_ATTITUDE_TARGET"
    out = run(core, 82, 100, fix=False)  # > 2 s: leader lost
    assert "SET_ATTITUDE_TARGET" not in kinds(out) and "leader lost" in core.reason
    out = run(core, 100, 140)
    assert "SET_ATTITUDE_TARGET" in kinds(out)


def test_other_systems_are_filtered():
    core = make_core()
    run(core, 0, 40)
    n = core.stats["ticks"]
    # ATTITUDE and HEARTBEAT of sysid 9 on the autopilot link: no ticks, no mode change
    core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mc.MODE_LOITER, True), 9, 1))
    for k in range(40, 60):
        core.on_message(AUTOPILOT, wire(mc.attitude(0.05 * k, 0.0, 0.0, 0.0), 9, 1))
    assert core.stats["ticks"] == n and core.commanding and core.mode == mc.MODE_GUIDED


def test_nan_is_never_sent():
    core = make_core()
    core.controller.act = lambda obs, inputs: np.array([np.nan, 0.0])
    out = run(core, 0, 40)
    assert "SET_ATTITUDE_TARGET" not in kinds(out) and "COMMAND_INT" not in kinds(out)
    assert core.stats["nonfinite_skipped"] > 0


def test_timesync_request_is_answered_with_autopilot_time():
    core = make_core()
    run(core, 0, 10)
    out = core.on_message(AUTOPILOT, wire(mc.timesync(0, 123), 1, 1))
    assert len(out) == 1 and out[0][1].ts1 == 123 and out[0][1].tc1 == int(round(0.45 * 1e9)) + 1


class _Constant(Controller):
    """A stand-in learned controller: always full right roll at the top airspeed (what a bad
    policy could ask for next to the leader)."""

    features = ("rho",)
    action_size = 2
    altitude_mode = "formation"
    name = "constant"

    def act(self, obs, inputs):
        return np.array([1.0, 1.0])

    def command(self, action):
        from formation_bridge.companion.bridge import Command

        return Command(ENV.airspeed_max_mps, float(action[1]) * ENV.roll_limit_rad, None)

    def normalise(self, cmd):
        lo, hi = ENV.airspeed_min_mps, ENV.airspeed_max_mps
        return np.array([2 * (cmd.airspeed_mps - lo) / (hi - lo) - 1, cmd.roll_rad / ENV.roll_limit_rad])


def _fly_range_profile(core, ranges_m):
    """Steps of :func:`step` but with the fix at the given ranges (one per 50 ms step); the roll
    setpoint (deg) of each step's SET_ATTITUDE_TARGET (None if none was sent), the guard flag, and
    the core's previous action with its last command."""
    rolls, guarding, prev = [], [], []
    for k, r in enumerate(ranges_m):
        t = 0.05 * k
        out = core.on_message(LEADER, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 2, 1))
        out += core.on_message(LEADER, wire(mc.attitude(t, 0.0, 0.0, 0.0), 2, 1))
        out += core.on_message(SENSOR, wire(mc.landing_target_body_frd(t, float(r), math.radians(45.0), 0.0), 1, 100))
        if k % 20 == 0:
            out += core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mc.MODE_GUIDED, True), 1, 1))
        out += core.on_message(AUTOPILOT, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 1, 1))
        out += core.on_message(AUTOPILOT, wire(mc.attitude(t, 0.0, 0.0, 0.0), 1, 1))
        sat = [m for _, m in out if m.get_type() == "SET_ATTITUDE_TARGET"]
        rolls.append(math.degrees(mc.decode_set_attitude_target(sat[-1]).roll_rad) if sat else None)
        guarding.append(core.guarding)
        prev.append((core.prev_action.copy(), core.last_command))
    return rolls, guarding, prev


@pytest.mark.parametrize("guard", [True, False])
def test_separation_guard_hands_a_learned_controller_over_to_the_law_near_the_leader(guard):
    """Range 30 m -> 12 m -> 16 m -> 25 m (the law's keep-out radius is 10 m: the guard engages
    below 15 m, releases above 17.5 m). Inside it the law flies, not the constant full-right roll."""
    cfg = BridgeConfig(envelope=ENV, sensor=sensor_profile("paper"), separation_guard=guard, params_timeout_s=0.0)
    core = BridgeCore(cfg, _Constant())
    profile = np.concatenate([np.full(60, 30.0), np.linspace(30, 12, 100), np.full(60, 12.0),
                              np.linspace(12, 16, 20), np.full(60, 16.0), np.linspace(16, 25, 40), np.full(60, 25.0)])
    rolls, guarding, prev = _fly_range_profile(core, profile)
    full = math.degrees(ENV.roll_limit_rad)
    at = np.cumsum([60, 100, 60, 20, 60, 40, 60]) - 1  # last step of each segment
    assert rolls[at[0]] == pytest.approx(full)  # 30 m: the policy flies
    if not guard:
        assert not any(guarding) and core.stats["guard_ticks"] == 0
        assert all(r == pytest.approx(full) for r in rolls[60:] if r is not None)
        return
    assert guarding[at[2]] and guarding[at[4]] and not guarding[at[6]]  # 12 m in; 16 m still in; 25 m out
    # while guarded, the policy's previous action is the law's command in the policy's own scaling
    action, cmd = prev[at[4]]
    np.testing.assert_allclose(action, _Constant().normalise(cmd), atol=1e-12)
    assert not np.allclose(action, [1.0, 1.0])
    assert rolls[at[2]] < full - 5 and rolls[at[6]] == pytest.approx(full)
    assert core.stats["guard_ticks"] > 100
    events = [e for _, e in core.events if "separation guard" in e]
    assert len(events) == 2 and "released" in events[1]


# -- a FAILED speed/altitude change holds the changes until the next heartbeat -----------------------------


SPEED, ALTITUDE = mc.mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE


def _fly_against_fc(core, k1, fc_mode=lambda t: mc.MODE_GUIDED, answer=None, tlog=None):
    """Steps of :func:`step` against a stand-in ArduPlane that answers every command: a GUIDED_CHANGE_*
    ``answer(t, msg)`` if given (else FAILED outside GUIDED, as ArduPlane), anything else ACCEPTED;
    its heartbeat (1 Hz) reports ``fc_mode(t)``. The leader's airspeed swings (24 +- 2 m/s) so that the
    law changes its airspeed command every tick or two. Every message received and sent goes into
    ``tlog`` (a TlogWriter) in the live shell's order. Returns (t, message sent) and (t, ACK result)."""
    sent, answers = [], []
    bridge_mav = mc.new_mav(1, 191)

    def feed(link, msg):
        if tlog is not None:
            tlog.write(msg.get_msgbuf())
        out = [m for _, m in core.on_message(link, msg)]
        for m in out:
            if tlog is not None:
                tlog.write(mc.pack(m, bridge_mav))
        return out

    for k in range(k1):
        t = 0.05 * k
        v_l = 24.0 + 2.0 * math.sin(2.0 * t)
        out = feed(LEADER, wire(mc.vfr_hud(v_l, v_l, 0.0, 0.5, 300.0, 0.0), 2, 1))
        out += feed(LEADER, wire(mc.attitude(t, 0.0, 0.0, 0.0), 2, 1))
        out += feed(SENSOR, wire(mc.landing_target_body_frd(t, 30.0, math.radians(45.0), 0.0), 1, 100))
        if k % 20 == 0:
            out += feed(AUTOPILOT, wire(mc.heartbeat_autopilot(fc_mode(t), True), 1, 1))
        out += feed(AUTOPILOT, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 1, 1))
        out += feed(AUTOPILOT, wire(mc.attitude(t, 0.0, 0.0, 0.0), 1, 1))
        for m in out:
            sent.append((t, m))
            if m.get_type() not in ("COMMAND_INT", "COMMAND_LONG"):
                continue
            if m.command not in (SPEED, ALTITUDE):
                result = mc.RESULT_ACCEPTED
            elif answer is not None:
                result = answer(t, m)
            else:
                result = mc.RESULT_ACCEPTED if fc_mode(t) == mc.MODE_GUIDED else mc.RESULT_FAILED
            answers.append((t, result))
            feed(AUTOPILOT, wire(mc.command_ack(m.command, result, 1, 191), 1, 1))
    return sent, answers


def _changes(sent, t0=-1.0, t1=math.inf):
    return [t for t, m in sent if m.get_type() == "COMMAND_INT" and m.command in (SPEED, ALTITUDE) and t0 <= t < t1]


def _rolls(sent, t0, t1):
    return [t for t, m in sent if m.get_type() == "SET_ATTITUDE_TARGET" and t0 <= t < t1]


def _leaves_guided(t):
    """GUIDED until 2.12 s, then LOITER (a pilot's switch): the 1 Hz heartbeat reports it at 3.0 s."""
    return mc.MODE_GUIDED if t < 2.12 else mc.MODE_LOITER


def test_a_failed_change_holds_speed_and_altitude_until_the_heartbeat_reports_the_mode():
    core = make_core()
    sent, answers = _fly_against_fc(core, 80, fc_mode=_leaves_guided)
    failed = [t for t, r in answers if r == mc.RESULT_FAILED]
    assert failed == [pytest.approx(2.15)]  # the first change after the switch, and none after it
    assert len(_changes(sent, 0.5, 2.12)) >= 10  # (the law changes its airspeed every tick or two)
    assert _changes(sent, 2.16) == []  # held, then (LOITER) no commanding at all
    # the roll setpoints went on until the heartbeat told the mode: the FAILED may be about the value
    assert len(_rolls(sent, 2.15, 3.0)) == 17 and _rolls(sent, 3.0, 4.0) == []
    assert not core.commanding and core.reason == "mode LOITER"
    assert core.stats["failed_holds"] == 1 and core.stats["denied"] == 1
    assert any("43000 FAILED: out of GUIDED since the last heartbeat? (mode GUIDED): held until the next autopilot "
               "heartbeat" in e for _, e in core.events)


def test_without_the_hold_every_change_before_the_heartbeat_was_answered_failed(monkeypatch):
    """The same flight as above with the hold switched off: what it saves."""
    from formation_bridge.companion import bridge

    monkeypatch.setattr(bridge, "GUIDED_CHANGE_COMMANDS", ())
    core = make_core()
    _, answers = _fly_against_fc(core, 80, fc_mode=_leaves_guided)
    assert len([r for _, r in answers if r == mc.RESULT_FAILED]) >= 8 and core.stats["failed_holds"] == 0


@pytest.mark.parametrize("result", [mc.RESULT_FAILED, mc.RESULT_DENIED])
def test_a_refused_value_in_guided_holds_only_if_failed_and_the_heartbeat_resumes(result):
    """ArduPlane 4.7 answers an out-of-range value FAILED (4.4-4.6: DENIED) while in GUIDED: FAILED holds
    the changes (not the roll) until the next heartbeat, which reports GUIDED: they resume, the refused
    one among them (re-sent). DENIED says nothing about the mode: no hold."""
    core = make_core()
    refused = []

    def answer(t, msg):
        if t > 1.5 and not refused:
            refused.append(t)
            return result
        return mc.RESULT_ACCEPTED

    sent, _ = _fly_against_fc(core, 60, answer=answer)
    (t_refused,) = refused
    assert len(_rolls(sent, 0.5, 3.0)) == 50 and core.commanding  # the roll never stopped
    held = _changes(sent, t_refused + 0.01, 2.0)
    if result == mc.RESULT_DENIED:
        assert held and core.stats["failed_holds"] == 0
        return
    assert held == [] and core.stats["failed_holds"] == 1
    assert _changes(sent, 2.0)[0] == pytest.approx(2.0)  # from the tick of the GUIDED heartbeat on: resumed
    assert core.airspeed_acked and not core.change_hold


def test_a_hold_replays_exactly_through_the_logged_acks(tmp_path):
    """replay feeds the logged COMMAND_ACKs to the core like the live bridge: the hold and its
    release recompute bit for bit; without the FAILED ACK in the log they would not."""
    import json

    from formation_bridge.companion.bridge import TlogWriter
    from formation_bridge.companion.replay import replay

    core = make_core()
    tlog = TlogWriter(tmp_path / "mavlink.tlog")
    try:
        _fly_against_fc(core, 100, fc_mode=lambda t: mc.MODE_LOITER if 2.12 <= t < 3.5 else mc.MODE_GUIDED,
                        tlog=tlog)
    finally:
        tlog.close()
    assert core.stats["failed_holds"] == 1
    (tmp_path / "bridge.json").write_text(json.dumps({"config": core.config_record()}))
    rep = replay(tmp_path / "mavlink.tlog")
    assert rep["exact"] is True and rep["ticks"] == core.stats["ticks"]
    assert rep["commands"]["airspeed"]["identical"] == rep["commands"]["airspeed"]["logged"] > 20

    # the same log without the FAILED ACK: the recomputed bridge keeps sending changes after 2.15 s
    parser = mc.new_mav(255, 0)
    data = (tmp_path / "mavlink.tlog").read_bytes()
    kept, i = bytearray(), 0
    while i < len(data):
        n = 8 + 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        msg = mc.parse(parser, data[i + 8:i + n])[0]
        if not (msg.get_type() == "COMMAND_ACK" and msg.result == mc.RESULT_FAILED):
            kept += data[i:i + n]
        i += n
    (tmp_path / "cut").mkdir()
    (tmp_path / "cut" / "mavlink.tlog").write_bytes(bytes(kept))
    (tmp_path / "cut" / "bridge.json").write_text((tmp_path / "bridge.json").read_text())
    cut = replay(tmp_path / "cut" / "mavlink.tlog")
    assert cut["exact"] is False and cut["first_difference"]["t_s"] > 2.15


def test_an_answer_addressed_to_another_sender_is_neither_counted_nor_held():
    """On a link shared with a ground station (sysid 255), its commands' answers reach the bridge
    too: a FAILED addressed to it must not hold the bridge's own changes. An unaddressed answer
    (target 0, a MAVLink 1 sender) still counts as the bridge's."""
    core = make_core()
    _fly_against_fc(core, 30)
    feed = lambda ack: core.on_message(AUTOPILOT, wire(ack, 1, 1))  # noqa: E731
    feed(mc.command_ack(SPEED, mc.RESULT_FAILED, 255, 190))
    feed(mc.command_ack(SPEED, mc.RESULT_FAILED, 1, 190))  # our system, another component
    assert not core.change_hold and core.stats["denied"] == 0 and core.stats["acks_for_others"] == 2
    feed(mc.command_ack(SPEED, mc.RESULT_FAILED, 0, 0))
    assert core.change_hold and core.stats["denied"] == 1 and core.stats["failed_holds"] == 1


def test_the_hold_is_per_command_and_a_guided_heartbeat_sends_both_again():
    """A FAILED speed change (4.7: also an airspeed outside the autopilot's AIRSPEED_MIN/MAX, in
    GUIDED) holds the speed changes only: the altitude ones go on. The next GUIDED heartbeat sends
    both again: a GUIDED -> other -> GUIDED switch between two heartbeats reset ArduPlane's targets."""
    from formation_bridge.companion.bridge import Setpoint

    core = make_core()
    _fly_against_fc(core, 30)
    kinds = lambda out: sorted(m.command for _, m in out if m.get_type() == "COMMAND_INT")  # noqa: E731
    core.on_message(AUTOPILOT, wire(mc.command_ack(SPEED, mc.RESULT_FAILED, 1, 191), 1, 1))
    assert core.change_hold == {SPEED} and core.stats["failed_holds"] == 1
    assert kinds(core._changes(Setpoint(30.0, 0.0, 350.0))) == [ALTITUDE]  # a new speed and a new altitude
    core.on_message(AUTOPILOT, wire(mc.command_ack(SPEED, mc.RESULT_FAILED, 1, 191), 1, 1))
    assert core.stats["failed_holds"] == 1  # one hold per command until the heartbeat
    core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mc.MODE_GUIDED, True), 1, 1))
    assert not core.change_hold and core.sent_airspeed is None and core.sent_altitude is None
    assert kinds(core._changes(Setpoint(30.0, 0.0, 350.0))) == [SPEED, ALTITUDE]  # both, though 350 m was sent


# -- the leader's airspeed target (NAV_CONTROLLER_OUTPUT, fed forward: docs/guidance.md) ---------------

TX[(2, 191)] = mc.new_mav(2, 191)


NO_FADE = GuidanceGains(leader_airspeed_feedforward_fade_s=1e9)  # (exp(-6 s / 1e9 s): 1 to 6e-9)
"""The law whose feed-forward never fades: what the plumbing tests below look at (the fade: its own test)."""


def _leader_target_run(k1, nco_cms=300.0, nco_comp=1, leader_mode=mc.MODE_AUTO, hb_comp=1, nco_until=None,
                       heartbeat=None, gains=NO_FADE):
    """A steady formation whose leader's autopilot also broadcasts its airspeed error (ArduPlane's cm/s;
    ``nco_cms(k)``: per step) and a heartbeat every second (``heartbeat(k)``: another message instead,
    or None for the default); the follower's commanded airspeed (the law's, with every tick's value)
    per tick, and telemetry.csv's airspeed_error_l_mps per tick."""
    core = make_core(gains)
    speeds = []
    for k in range(k1):
        if k % 20 == 0:
            hb = heartbeat(k) if heartbeat else None
            core.on_message(LEADER, wire(hb or mc.heartbeat_autopilot(leader_mode, True), 2, hb_comp))
        if nco_cms is not None and (nco_until is None or k < nco_until):
            nco = mc.nav_controller_output(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            nco.aspd_error = nco_cms(k) if callable(nco_cms) else nco_cms  # as a leader puts it on the wire
            core.on_message(LEADER, wire(nco, 2, nco_comp))
        step(core, k)
        value = core.rows[-1][TELEMETRY_COLUMNS.index("cmd_airspeed_mps")] if core.rows else ""
        speeds.append(float(value) if value else math.nan)
    return np.array(speeds), [row[TELEMETRY_COLUMNS.index("airspeed_error_l_mps")] for row in core.rows]


def test_the_leaders_airspeed_error_is_fed_forward_in_arduplanes_units():
    plain, _ = _leader_target_run(80, nco_cms=None)
    ahead, ahead_used = _leader_target_run(80, nco_cms=300.0)  # +3 m/s: the leader has been told to speed up
    assert np.isfinite(plain[-20:]).all()
    np.testing.assert_allclose(ahead[-20:] - plain[-20:], 3.0, atol=2e-4)  # the csv's 4 decimals
    assert ahead_used[-20:] == ["3.0000"] * 20  # telemetry.csv records what the law used
    slower, _ = _leader_target_run(80, nco_cms=-250.0)
    np.testing.assert_allclose(slower[-20:] - plain[-20:], -2.5, atol=2e-4)


def test_the_feed_forward_fades_with_the_age_of_the_leaders_target():
    """The leader's target (its airspeed + its error) held at +3 m/s fades as exp(-age / 4 s) from the
    tick it was first seen (a leader that cannot reach its target -- drag-limited in a descent --
    must not hold the follower off its slot); +0.3 m/s more at 3 s is not a change (under
    LEADER_TARGET_STEP_MPS): it goes on fading from the first; +1 m/s at 6 s restarts the age."""
    fade = GuidanceGains().leader_airspeed_feedforward_fade_s
    assert fade == 4.0
    plain, _ = _leader_target_run(200, nco_cms=None, gains=GuidanceGains())
    cms = lambda k: 300.0 if k < 60 else (330.0 if k < 120 else 400.0)  # noqa: E731
    got, used = _leader_target_run(200, nco_cms=cms, gains=GuidanceGains())
    diff, t = got - plain, 0.05 * np.arange(200)
    first = int(np.flatnonzero(np.array(used) != "0.0000")[0])  # the tick the law first had it
    t0 = t[first]
    np.testing.assert_allclose(diff[first:60], 3.0 * np.exp(-(t[first:60] - t0) / fade), atol=2e-4)
    np.testing.assert_allclose(diff[61:120], 3.3 * np.exp(-(t[61:120] - t0) / fade), atol=2e-4)
    np.testing.assert_allclose(diff[121:], 4.0 * np.exp(-(t[121:] - t[120]) / fade), atol=2e-4)
    assert diff[125] > 3.0 > 1.0 > diff[115]  # the restart, against what was left
    # the law before the fade (a record or manifest without the gain): the whole error, for ever
    still, _ = _leader_target_run(200, nco_cms=cms)
    np.testing.assert_allclose((still - plain)[121:], 4.0, atol=2e-4)


def test_the_targets_age_counts_from_when_the_leader_starts_flying_it():
    """A leader sending +3 m/s in MANUAL for 5 s, then AUTO: the feed-forward starts whole at the
    AUTO heartbeat (k 100) and fades from there, not from the first message (it was ~0.8 m/s at
    once before). One non-finite leader airspeed (a VFR_HUD on the wire at k 140) neither becomes
    the target nor restarts its age."""
    fade = GuidanceGains().leader_airspeed_feedforward_fade_s
    plain, _ = _leader_target_run(200, nco_cms=None, gains=GuidanceGains())
    nan_hud = mc.mavlink.MAVLink_vfr_hud_message(math.nan, 24.0, 0, 50, 300.0, 0.0)
    other = lambda k: mc.heartbeat_autopilot(mc.MODE_MANUAL, True) if k < 100 else (nan_hud if k == 140 else None)  # noqa: E731
    got, used = _leader_target_run(200, heartbeat=other, gains=GuidanceGains())
    diff, t = got - plain, 0.05 * np.arange(200)
    assert set(used[:100]) == {"0.0000"}  # MANUAL: not used
    np.testing.assert_allclose(diff[100:140], 3.0 * np.exp(-(t[100:140] - t[100]) / fade), atol=2e-4)
    np.testing.assert_allclose(diff[141:], 3.0 * np.exp(-(t[141:] - t[100]) / fade), atol=2e-4)


@pytest.mark.parametrize("case", ["manual_leader", "companion_heartbeat", "companion_nco", "absurd", "nan"])
def test_a_leaders_airspeed_error_is_not_used_unless_its_autopilot_flies_it(case):
    """Only the leader *autopilot's* NAV_CONTROLLER_OUTPUT (component 1), in a mode whose throttle
    flies the airspeed target, and a plausible value: a companion's heartbeat (MAV_AUTOPILOT_INVALID)
    does not switch anything, and NaN or 10 km/s never reaches the command."""
    plain, _ = _leader_target_run(80, nco_cms=None)
    kw = {"manual_leader": {"leader_mode": mc.MODE_MANUAL}, "companion_heartbeat": {"hb_comp": 191},
          "companion_nco": {"nco_comp": 191}, "absurd": {"nco_cms": 1e6}, "nan": {"nco_cms": math.nan}}[case]
    got, got_used = _leader_target_run(80, **kw)
    np.testing.assert_array_equal(got[-20:], plain[-20:])
    assert set(got_used[-20:]) == {"0.0000"}


def test_a_leaders_airspeed_error_goes_stale_with_the_leader_timeout():
    """The leader stops sending NAV_CONTROLLER_OUTPUT at step 40 (2 s), its other broadcast goes on:
    the error is used until leader_timeout_s (2 s) after the last one, then no more."""
    plain, _ = _leader_target_run(160, nco_cms=None)
    got, _ = _leader_target_run(160, nco_cms=300.0, nco_until=40)
    diff = got - plain
    np.testing.assert_allclose(diff[50:79], 3.0, atol=2e-4)  # within 2 s of the last (t 1.95 s)...
    np.testing.assert_allclose(diff[81:], 0.0, atol=2e-4)  # ...and not one tick more (t 3.95 / 4.0: the edge)


@pytest.mark.parametrize("case", ["to_manual", "disarmed", "invalid_heartbeat_from_component_1"])
def test_the_leaders_heartbeat_switches_the_feed_forward(case):
    """AUTO, then from 2 s (k 40) other heartbeats: MANUAL or AUTO disarmed turn the feed-forward off
    at once; component-1 heartbeats that are not an autopilot's (MAV_AUTOPILOT_INVALID) leave it on
    until the autopilot's last one (t 1 s) is older than heartbeat_timeout_s (3 s)."""
    plain, _ = _leader_target_run(120, nco_cms=None)
    other = {"to_manual": mc.heartbeat_autopilot(mc.MODE_MANUAL, True),
             "disarmed": mc.heartbeat_autopilot(mc.MODE_AUTO, False),
             "invalid_heartbeat_from_component_1": mc.heartbeat_companion()}[case]
    got, _ = _leader_target_run(120, heartbeat=lambda k: other if k >= 40 else None)
    diff = got - plain
    np.testing.assert_allclose(diff[25:40], 3.0, atol=2e-4)  # on, before
    if case != "invalid_heartbeat_from_component_1":
        np.testing.assert_allclose(diff[41:], 0.0, atol=2e-4)
    else:
        np.testing.assert_allclose(diff[41:80], 3.0, atol=2e-4)  # the autopilot's heartbeat still fresh...
        np.testing.assert_allclose(diff[81:], 0.0, atol=2e-4)  # ...and stale from t 4.0 s on


def test_the_leaders_broadcast_pitch_turns_its_turn_rate_about_its_velocity():
    """A banked leader broadcasting its pitch: the law and the estimator take its turn banked about the
    airspeed vector (``relative.turn_rate_about_velocity`` of its roll, pitch, climb and airspeed,
    float32 on the wire), not ``g tan(phi) / V``; the commands differ from a level leader's."""
    from formation_bridge.physics.relative import turn_rate_about_velocity

    phi, theta = math.radians(16.0), math.radians(6.4)

    def fly(pitch):
        core = make_core()
        seen = []
        act = core.controller.act
        core.controller.act = lambda obs, inputs: (seen.append(inputs), act(obs, inputs))[1]
        run(core, 0, 60, leader_attitude=(phi, pitch, 0.0))
        return core, seen[-1], core.rows[-1][TELEMETRY_COLUMNS.index("cmd_roll_deg")]

    core, inputs, roll = fly(theta)
    on_wire = mc.decode_attitude(wire(mc.attitude(0.0, phi, theta, 0.0), 2, 1))
    expected = turn_rate_about_velocity(on_wire.roll_rad, on_wire.pitch_rad, 0.0, 24.0)
    assert inputs.turn_rate_l == expected and core.estimator.inputs.turn_rate_l == expected
    assert 0.99 < expected / (9.80665 * math.tan(on_wire.roll_rad) / 24.0) < 0.995
    # the law flies it: the same roll without the pitch (g tan(phi) / V exactly) commands another roll
    _, inputs_level, roll_level = fly(0.0)
    assert inputs_level.turn_rate_l == pytest.approx(9.80665 * math.tan(on_wire.roll_rad) / 24.0, rel=1e-6)
    assert roll_level != roll


def _interval_requests(msgs):
    return [(int(m.param1), m.param2) for m in msgs if m.get_type() == "COMMAND_LONG" and m.command == 511]


def test_a_stopped_attitude_stream_is_asked_for_again_with_the_heartbeat():
    """A SET_MESSAGE_INTERVAL of someone else's (a spoof of the bridge's ids on an unsigned link) that
    stops ATTITUDE and HEARTBEAT left the bridge without a clock and without the heartbeats its stream
    check runs on: it never asked again. Counted in the autopilot's other messages, it does."""
    core = make_core()
    run(core, 0, 40)
    out = []
    for _ in range(39):  # VFR_HUD still flows, ATTITUDE and HEARTBEAT do not
        out += [m for _, m in core.on_message(AUTOPILOT, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 1, 1))]
    assert _interval_requests(out) == []
    out = [m for _, m in core.on_message(AUTOPILOT, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 1, 1))]
    asked = dict(_interval_requests(out))
    assert asked[mc.MSG_ID_HEARTBEAT] == 0.0 and asked[mc.MSG_ID_ATTITUDE] == 50_000.0
    assert set(asked) == {mc.MSG_ID_HEARTBEAT, *core.cfg.streams_s} and core.stats["streams_rerequested"] == 1
    assert any("no ATTITUDE in 40" in e for _, e in core.events)
    run(core, 40, 45)  # the clock moves again: the count starts over
    assert core._without_clock < 10


def test_a_stopped_heartbeat_stream_is_asked_for_again():
    """ATTITUDE flows, the heartbeat stopped: commanding stops, and HEARTBEAT is asked for at its
    default rate (interval 0) once the timeout passed, again every command_retry_s."""
    core = make_core()
    run(core, 0, 40)
    out = run(core, 40, 140, heartbeat=False)
    t_asked = [m for m in out if m.get_type() == "COMMAND_LONG" and m.command == 511 and int(m.param1) == 0]
    assert core.reason == "no autopilot heartbeat"
    # the last heartbeat at t = 0.95 s, the timeout 3 s: asked at 4, 5 and 6 s (the run ends at 6.95 s)
    assert len(t_asked) == 3 and all(m.param2 == 0.0 for m in t_asked)
    out = run(core, 140, 170)  # heartbeats again: no more requests
    assert not [m for m in out if m.get_type() == "COMMAND_LONG" and m.command == 511 and int(m.param1) == 0]


def test_the_tecs_height_for_speed_is_added_through_a_low_pass():
    """The altitude demand raised by TECS's height-for-speed trade (V_dem^2 - V^2) / 2g follows the
    trade's steady value, not each tick's airspeed: added raw, an airspeed swinging +-1 m/s at 3 s
    (SITL's plane in the turn of circle_paper) swung the demand +-2.6 m and kept a limit cycle going."""
    from formation_bridge.companion.autopilot_limits import flight_limits, tecs_height_for_speed_m

    core = make_core()
    core.limits = flight_limits(ENV, {"TECS_SPDWEIGHT": 1.0})
    core.sent_airspeed = 28.0
    out, raw = [], []
    for k in range(600):  # 30 s at 20 Hz
        core.t_s = 0.05 * k
        v = 25.3 + math.sin(2 * math.pi * core.t_s / 3.0)
        out.append(core._tecs_height_m(28.0, v))
        raw.append(tecs_height_for_speed_m(1.0, 28.0, v))
    tail, raw_tail = np.array(out[300:]), np.array(raw[300:])
    assert np.ptp(raw_tail) > 4.5 and np.ptp(tail) < 0.6  # the 3 s swing attenuated ~x10
    assert np.mean(tail) == pytest.approx(np.mean(raw_tail), abs=0.5)
    assert out[0] == pytest.approx(raw[0])  # the first tick of a spell of commanding starts at the trade
    core.t_s += 5.0  # a pause in commanding: starts again from the trade
    assert core._tecs_height_m(28.0, 27.0) == pytest.approx(tecs_height_for_speed_m(1.0, 28.0, 27.0))


def _turning(core, k0, k1, bank_deg, rate_fraction, v=25.7):
    """Steps of a steady turn at ``bank_deg`` whose yaw rate is ``rate_fraction`` of the coordinated
    turn's (g tan(bank) / V): the own ATTITUDE carries the bank and the body rates of that yaw rate."""
    phi = math.radians(bank_deg)
    psi_dot = rate_fraction * 9.80665 * math.tan(phi) / v
    out = []
    for k in range(k0, k1):
        t = 0.05 * k
        out += core.on_message(LEADER, wire(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), 2, 1))
        out += core.on_message(LEADER, wire(mc.attitude(t, 0.0, 0.0, 0.0), 2, 1))
        out += core.on_message(SENSOR, wire(mc.landing_target_body_frd(t, 30.0, math.radians(45.0), 0.0), 1, 100))
        if k % 20 == 0:
            out += core.on_message(AUTOPILOT, wire(mc.heartbeat_autopilot(mc.MODE_GUIDED, True), 1, 1))
        out += core.on_message(AUTOPILOT, wire(mc.vfr_hud(v, v, 0.0, 0.5, 300.0, 0.0), 1, 1))
        out += core.on_message(AUTOPILOT, wire(mc.attitude(t, phi, 0.0, psi_dot * t, 0.0, psi_dot * math.sin(phi),
                                                           psi_dot * math.cos(phi)), 1, 1))
    return [m for _, m in out]


@pytest.mark.parametrize("fraction, expected", [(0.72, 0.72), (1.0, 1.0), (0.95, 1.0)])
def test_the_roll_sent_makes_the_turn_rate_the_controller_meant(fraction, expected, monkeypatch):
    """An airframe that turns at 0.72 of a coordinated turn's rate for its bank (ArduPlane SITL's
    plane: 23.6 deg of bank for the leader's 16.4 deg circle) gets its roll scaled so that the turn
    rate is the controller's, tan(sent) = tan(roll) / 0.72; one within the dead-band (0.95) or
    coordinated keeps the controller's roll exactly."""
    core, plain = make_core(), make_core()
    monkeypatch.setattr(plain, "_learn_turn_gain", lambda att: None)  # the same controller, never scaled
    out = _turning(core, 0, 1200, 23.6, fraction)  # 60 s: three time constants of the estimate
    ref = _turning(plain, 0, 1200, 23.6, fraction)
    assert core.turn_gain == pytest.approx(expected, abs=0.01)
    assert core.summary()["turn_gain_estimate"] == pytest.approx(fraction, abs=0.01)
    rolls = [mc.decode_set_attitude_target(m).roll_rad for m in out if m.get_type() == "SET_ATTITUDE_TARGET"]
    rolls_ref = [mc.decode_set_attitude_target(m).roll_rad for m in ref if m.get_type() == "SET_ATTITUDE_TARGET"]
    assert len(rolls) == len(rolls_ref) > 1000
    if expected == 1.0:
        assert rolls == rolls_ref
    else:  # (the ticks since the gain is flown whose scaled roll is inside the 45 deg limit)
        pairs = [(a, b) for a, b in zip(rolls[-400:], rolls_ref[-400:], strict=True)
                 if math.radians(2) < abs(b) and abs(math.atan(math.tan(b) / core.turn_gain)) < math.radians(44)]
        assert len(pairs) > 10
        assert all(math.tan(a) == pytest.approx(math.tan(b) / core.turn_gain, rel=1e-4) for a, b in pairs)
    assert any("turn gain" in e for _, e in core.events) == (expected != 1.0)
