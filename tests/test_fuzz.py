"""Fuzzing (issue #8): mutated and random MAVLink frames into the bridge and the simulated FC while
a legitimate stream runs; and the regressions the fuzzer found.

The harness is ``scripts/fuzz_mavlink.py`` (which runs the full 100,000-frame campaigns); here the
same functions run with fewer frames. Two identity modes: ``foreign`` fuzz (corrupt frames, and
valid ones from other systems) must not change a single decision; ``spoof`` fuzz keeps the
legitimate ids (unsigned MAVLink cannot tell those from the real thing) and must not crash, hang
or put a non-finite number anywhere, and the stream must recover once it stops.
"""

import importlib.util
import math
import socket
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import AUTOPILOT, SENSOR, Link
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.sim.flight_controller import Endpoint, FcParams, FlightController, OwnState
from formation_bridge.testing import netfault as nf

ALTITUDE = mc.mavlink.MAV_CMD_GUIDED_CHANGE_ALTITUDE
_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "fuzz_mavlink.py"
_spec = importlib.util.spec_from_file_location("fuzz_mavlink", _SCRIPT)
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["fuzz_mavlink"] = fuzz
_spec.loader.exec_module(fuzz)

ENV = load_airframe("aerosonde").envelope


@pytest.fixture(scope="module")
def corpus():
    return fuzz.codec_corpus()


@pytest.fixture(autouse=True)
def _quiet_numpy():
    # spoofed airspeeds of 0 or 3e38 make the observation divide by zero / overflow (it is then
    # refused as non-finite, which is what is tested); the warnings are noise here
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)
        yield


# -- the mutator -------------------------------------------------------------------------------------------


def test_mutator_is_seeded_and_makes_every_kind(corpus):
    a = nf.FrameMutator(corpus[0], seed=7)
    b = nf.FrameMutator(corpus[0], seed=7)
    first = [a.next() for _ in range(2000)]
    assert first == [b.next() for _ in range(2000)]
    assert set(a.counts) == set(nf.FrameMutator.KINDS)
    assert first != [nf.FrameMutator(corpus[0], seed=8).next() for _ in range(2000)]


def test_corrupt_kinds_never_reproduce_the_real_frame(corpus):
    real = set(nf.split_frames(b"".join(corpus[0])))
    m = nf.FrameMutator(corpus[0], seed=1, kinds=dict.fromkeys(("bitflip", "bytes", "crc", "length"), 1.0))
    assert not any(m.next()[1] in real for _ in range(5000))


def test_a_corrupt_mutant_whose_crc_happens_to_stay_valid_is_made_invalid(corpus):
    """A corruption of the real frame that keeps its CRC valid (a CRC-16 collision, ~1 in 65,536
    corrupt mutants; one in a 20,000-frame run carried the bridge's own identity to the FC) is no
    corruption: ``_changed`` breaks the CRC, so a corrupt kind never reaches the application."""
    m = nf.FrameMutator(corpus[0], seed=1)
    original = next(f for f in m.corpus if len(f) > 20)
    collided = bytearray(nf.with_crc(bytes(original[:12]) + bytes([original[12] ^ 0x5A]) + bytes(original[13:])))
    assert nf.with_crc(collided) == bytes(collided)  # (what a collision looks like: valid, not the real frame)
    out = m._changed(collided, original, 12)
    assert out != original and nf.with_crc(out) != out
    assert not mc.parse(mc.new_mav(1, 1), out)


def test_a_foreign_frame_cut_short_is_foreign_before_the_cut(corpus):
    """A truncated datagram's frame may be completed by the next part of a concat (it was once: a
    real bridge setpoint cut one byte short, the next part starting with that byte): with
    keep_identity False its source is foreign whatever the cut, never the follower, leader or GCS."""
    m = nf.FrameMutator(corpus[1], seed=3, keep_identity=False, kinds={"truncate": 1.0})
    outs = [m.next()[1] for _ in range(3000)]
    heads = [d for d in outs if len(d) > 5 and d[0] == nf.MAGIC_V2]
    assert len(heads) > 2500
    assert not [d for d in heads if d[5] in (0, 1, 2, 255)]


def test_valid_crc_kinds_parse_and_foreign_ones_leave_our_systems(corpus):
    """A mutant with its CRC made valid reaches the application; with keep_identity False it
    comes from (and, for commands, goes to) a system that is neither the follower nor the leader,
    nor broadcast (0: ArduPilot acts on it), also when its payload was cut before the target field."""
    m = nf.FrameMutator(corpus[1], seed=2, keep_identity=False,
                        kinds=dict.fromkeys(("field", "field_nonfinite", "msgid", "extend", "v1", "replay", "truncate",
                                             "length"), 1.0))
    parsed = 0
    for _ in range(3000):
        for msg in mc.parse(mc.new_mav(1, 1), m.next()[1]):
            if msg.get_type().startswith("UNKNOWN"):  # an id pymavlink does not know: no header to read
                continue
            parsed += 1
            assert msg.get_srcSystem() not in (0, 1, 2, 255)
            if hasattr(msg, "target_system"):
                assert msg.target_system not in (0, 1, 2, 255)
    assert parsed > 2000


def test_nonfinite_field_mutation_really_carries_nan_or_inf(corpus):
    m = nf.FrameMutator(corpus[0], seed=3, kinds={"field_nonfinite": 1.0})
    bad = 0
    for _ in range(500):
        for msg in mc.parse(mc.new_mav(1, 191), m.next()[1]):
            bad += bool(fuzz.nonfinite_fields(msg))
    assert bad > 400


# -- level (a): in-process ----------------------------------------------------------------------------------


def test_bridge_core_foreign_fuzz_changes_no_decision(corpus):
    r = fuzz.fuzz_bridge_core(20_000, seed=0, keep_identity=False, corpus=corpus[0], steps=800)
    assert r["nonfinite_out"] == []
    assert r["commands"] == r["reference_commands"] == 800
    assert r["same_setpoints"] == 1.0  # every setpoint bit-identical to the fuzz-free flight
    p = r["parse"]
    assert min(p.get(k, 0) for k in ("bad_crc", "bad_prefix", "bad_incompat_flags", "unknown_msgid")) > 100
    assert p["parsed"] > 10_000 and r["ignored"] > 5_000  # valid frames of other systems, filtered


def test_bridge_core_spoofed_fuzz_never_crashes_nor_sends_nonfinite_and_recovers(corpus):
    r = fuzz.fuzz_bridge_core(20_000, seed=1, keep_identity=True, corpus=corpus[0], steps=800, tail_steps=100)
    assert r["nonfinite_out"] == []
    assert r["commands"] > 0.3 * r["reference_commands"]  # spoofed heartbeats (other modes) stop it, at once
    assert r["commanded_in_tail"] == 1.0 and r["commanding_at_end"]  # the fuzz stops: every tick commands again
    assert r["nonfinite_skipped"] > 0  # NaN/inf/huge inputs reached the decision and were refused there


@pytest.mark.parametrize("keep_identity", [False, True])
def test_flight_controller_fuzz_keeps_setpoints_finite_and_honours_the_bridge(corpus, keep_identity):
    r = fuzz.fuzz_flight_controller(20_000, seed=0, keep_identity=keep_identity, corpus=corpus[1], steps=800)
    assert r["n_violations"] == 0, r["violations"]  # setpoints finite, inside the envelope; replies finite
    assert r["legit_setpoints_honoured"] == 1.0
    assert r["parse"]["bad_crc"] > 1000 and r["parse"]["parsed"] > 10_000
    if not keep_identity:
        assert r["fc"]["set_attitude_target"] == 800  # only the bridge's: none of another system's
    else:
        assert r["fc"]["set_attitude_target"] > 800 and r["fc"]["denied"] > 0  # spoofs taken, bad ones refused


# -- regressions the fuzzer found ----------------------------------------------------------------------------


def _fc() -> FlightController:
    return FlightController(FcParams(ENV, airspeed_cruise_mps=24.0), 0.0, OwnState(0.0, 0.0, 300.0, 0.0, 24.0))


def _wire(msg, sysid=1, compid=191, rx_ids=(1, 1)):
    return mc.parse(mc.new_mav(*rx_ids), mc.pack(msg, mc.new_mav(sysid, compid)))[0]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_fc_refuses_commands_with_nonfinite_integer_params(bad):
    """fc_sim crashed (int(NaN): ValueError, int(inf): OverflowError) on a COMMAND_LONG / COMMAND_INT
    whose integer-valued parameter was NaN or inf; now the command is refused and acknowledged."""
    m = mc.mavlink
    fc = _fc()
    cases = [
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_SET_MESSAGE_INTERVAL, 0, bad, 50000, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, bad, 12, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_DO_SET_MODE, 0, 1, bad, 0, 0, 0, 0, 0),
        m.MAVLink_command_long_message(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, bad, 0, 0, 0, 0, 0),
        m.MAVLink_command_int_message(1, 1, 0, m.MAV_CMD_GUIDED_CHANGE_SPEED, 0, 0, bad, 22, 0, 0, 0, 0, 0),
    ]
    for msg in cases:
        (ack,) = fc.handle(_wire(msg), 1.0, OwnState(0.0, 0.0, 300.0, 0.0, 24.0))
        assert ack.result != mc.RESULT_ACCEPTED
    assert fc.mode == mc.MODE_GUIDED and fc.armed and fc.target_airspeed_mps == 24.0


def test_bridge_never_sends_a_value_beyond_float32():
    """A spoofed leader VFR_HUD climb of 3e38 made the formation altitude setpoint (climb fed
    forward through the altitude gain, / 0.405) 7e38: finite in float64, but ``struct.pack('f')``
    raised OverflowError in the shell's send and the bridge died. The leader's climb is now fed
    forward only within the autopilot's climb/sink limits (TECS_CLMB_MAX 4 m/s here): the altitude
    sent stays within 300 m + r sin(xi) + 4 / 0.405; a value beyond float32 that still got through
    would count as non-finite (the tick skipped), and the codec refuses one."""
    core = fuzz.make_core()
    stream = fuzz.FormationStream(0)
    rx = {n: mc.new_mav(1, 191) for n in ("autopilot", "sensor", "leader")}
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": "leader"}
    climb = mc.mavlink.MAVLink_vfr_hud_message(24.0, 24.0, 0, 50, 300.0, 3e38)
    tx = mc.new_mav(1, 191)
    sent, altitudes = 0, []
    for k in range(60):
        for link, data in stream.step(k):
            if k >= 40 and link == "sensor":
                for msg in mc.parse(rx["leader"], mc.pack(climb, mc.new_mav(2, 1))):
                    core.on_message("leader", msg)
            for msg in mc.parse(rx[link], data):
                for _, out in core.on_message(role[link], msg):
                    mc.pack(out, tx)  # raised OverflowError before the fix
                    sent += k >= 40 and out.get_type() == "SET_ATTITUDE_TARGET"
                    if k >= 40 and out.get_type() == "COMMAND_INT" and out.command == ALTITUDE:
                        altitudes.append(out.z)
    assert sent == 20 and core.stats["nonfinite_skipped"] == 0
    assert altitudes and max(altitudes) <= 300.0 + 30.0 * math.sin(0.02) + 4.0 / 0.405 + 0.1
    with pytest.raises(mc.NonFiniteFieldError):
        mc.change_altitude(1, 1e39)


@pytest.mark.parametrize("airspeed_l", [0.0, -0.0])
def test_controller_arithmetic_error_skips_the_tick(airspeed_l):
    """The baseline's scalar law divides by the leader's airspeed: a spoofed leader VFR_HUD of 0 m/s
    raised ZeroDivisionError out of the bridge (math, unlike numpy, raises). Now the tick is skipped."""
    core = fuzz.make_core()
    stream = fuzz.FormationStream(0)
    rx = {n: mc.new_mav(1, 191) for n in ("autopilot", "sensor", "leader")}
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": "leader"}
    still = mc.mavlink.MAVLink_vfr_hud_message(airspeed_l, 0.0, 0, 50, 300.0, 0.0)
    sent = []
    for k in range(30):
        for link, data in stream.step(k):
            if k == 20 and link == "sensor":
                core.on_message("leader", mc.parse(rx["leader"], mc.pack(still, mc.new_mav(2, 1)))[0])
            for msg in mc.parse(rx[link], data):
                sent += [(k, m.get_type()) for _, m in core.on_message(role[link], msg)]
    assert (20, "SET_ATTITUDE_TARGET") not in sent and (21, "SET_ATTITUDE_TARGET") in sent
    assert core.stats["controller_errors"] + core.stats["nonfinite_skipped"] >= 1 and core.commanding


def test_landing_target_from_another_system_is_not_a_fix():
    """Any system's LANDING_TARGET on the sensor link was fused (another vehicle's precision-landing
    target, a spoof); the sensor is a component of the follower."""
    core = fuzz.make_core()
    stream = fuzz.FormationStream(0)
    rx = mc.new_mav(1, 191)
    for k in range(20):
        for link, data in stream.step(k):
            for msg in mc.parse(rx, data):
                core.on_message({"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": "leader"}[link], msg)
    fixes = core.stats["fixes"]
    other = _wire(mc.landing_target_body_frd(1.0, 80.0, 0.0, 0.0), sysid=7, compid=100, rx_ids=(1, 191))
    core.on_message(SENSOR, other)
    assert core.stats["ignored"] == 1 and not core._held
    for link, data in stream.step(20):
        for msg in mc.parse(rx, data):
            core.on_message({"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": "leader"}[link], msg)
    assert core.stats["fixes"] == fixes + 1 and core.fix.range_m == pytest.approx(30.0, abs=2.0)


def test_parse_datagram_drops_a_cut_off_frame_instead_of_the_next_datagram():
    tx = mc.new_mav(1, 1)
    good = [mc.pack(mc.attitude(0.05 * k, 0.0, 0.0, 0.0), tx) for k in range(3)]
    cut = good[0][:7]
    stream, datagram = mc.new_mav(1, 191), mc.new_mav(1, 191)
    swallowed = mc.parse(stream, cut) + mc.parse(stream, good[1])  # a byte stream joins the two
    assert "ATTITUDE" not in [m.get_type() for m in swallowed]
    assert mc.parse_datagram(datagram, cut) == []
    assert [m.time_boot_ms for m in mc.parse_datagram(datagram, good[1]) + mc.parse_datagram(datagram, good[2])] == [
        50, 100]


def _udp_pair():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    a.bind(("127.0.0.1", 0))
    return a


def test_fc_endpoint_and_bridge_link_survive_a_truncated_datagram():
    """Over UDP, a truncated or length-corrupted frame must not swallow the next (legitimate)
    datagram, neither in the simulated FC's endpoint nor in the bridge's pymavlink link."""
    tx = mc.new_mav(1, 191)
    ep = Endpoint("127.0.0.1", 0, 1, 1)
    sender = _udp_pair()
    try:
        frames = [mc.pack(mc.heartbeat_companion(), tx) for _ in range(3)]
        for data in (frames[0][:9], frames[1], bytes([0xFD, 200, 0, 0]), frames[2]):
            sender.sendto(data, ("127.0.0.1", ep.port))
        time.sleep(0.05)
        assert [m.get_type() for m in ep.receive()] == ["HEARTBEAT", "HEARTBEAT"]
        assert ep.rx_stats()["datagrams"] == 4
    finally:
        sender.close()
        ep.sock.close()
    server = _udp_pair()
    link = Link(f"udpout:127.0.0.1:{server.getsockname()[1]}", AUTOPILOT, sysid=1, target_sysid=1)
    try:
        link.send(mc.heartbeat_companion())
        _, addr = server.recvfrom(1000)
        fc_tx = mc.new_mav(1, 1)
        att = [mc.pack(mc.attitude(0.05 * k, 0.0, 0.0, 0.0), fc_tx) for k in range(3)]
        for data in (att[0][:12], att[1], att[0][:3], att[2], att[0] + att[1][:5]):
            server.sendto(data, addr)
        time.sleep(0.05)
        got = []
        while (msg := link.recv()) is not None:
            got.append(msg)
        assert [m.time_boot_ms for m in got if m.get_type() == "ATTITUDE"] == [50, 100, 0]
        assert link.conn.sysid_state[1].messages["ATTITUDE"].time_boot_ms == 0  # mavutil's own state still fed
    finally:
        link.close()
        server.close()


def _feed(core, stream, k0, k1, clock_offset_s=0.0, heartbeat=True):
    rx = {n: mc.new_mav(1, 191) for n in ("autopilot", "sensor", "leader")}
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": "leader"}
    out = []
    for k in range(k0, k1):
        for link, data in stream.step(k):
            msg = mc.parse(rx[link], data)[0]
            if clock_offset_s and msg.get_type() == "ATTITUDE":
                msg.time_boot_ms = max(0, msg.time_boot_ms - int(round(clock_offset_s * 1000)))
            if clock_offset_s and msg.get_type() == "LANDING_TARGET":
                msg.time_usec = max(0, msg.time_usec - int(round(clock_offset_s * 1e6)))
            if msg.get_type() == "HEARTBEAT" and not heartbeat:
                continue
            out += [m for _, m in core.on_message(role[link], msg)]
    return out


def test_autopilot_reboot_restarts_the_estimate_and_waits_for_a_heartbeat():
    """When the autopilot clock goes back (a reboot) the estimate restarts and the bridge waits for a
    new heartbeat: kept on the old clock, the estimate would not predict again until the new clock
    caught up, and a heartbeat stamped on it would pass the timeout, so the bridge would command a
    rebooted autopilot it has not heard."""
    core, stream = fuzz.make_core(), fuzz.FormationStream(0)
    _feed(core, stream, 0, 200)  # 10 s
    assert core.commanding
    out = _feed(core, stream, 200, 240, clock_offset_s=9.0, heartbeat=False)  # t = 1.0 ... 2.95 s, silent
    assert "SET_ATTITUDE_TARGET" not in [m.get_type() for m in out]
    assert core.reason == "no autopilot heartbeat" and any("clock went back" in e for _, e in core.events)
    out = _feed(core, stream, 240, 300, clock_offset_s=9.0)  # heartbeats again on the new clock
    assert "SET_ATTITUDE_TARGET" in [m.get_type() for m in out] and core.commanding
    assert core.estimator.state.t_s == pytest.approx(core.t_s, abs=0.06)  # predicting on the new clock
    assert core.summary()["estimator"]["accepted"] > 250  # counts of the replaced estimator kept


def test_a_stray_attitude_far_off_the_clock_is_held_not_followed():
    core, stream = fuzz.make_core(), fuzz.FormationStream(0)
    _feed(core, stream, 0, 100)
    events = len(core.events)
    for k, t_ms in ((100, 10), (101, 4_000_000_000)):  # a replayed old one, a corrupt future one
        core.on_message(AUTOPILOT, _wire(mc.mavlink.MAVLink_attitude_message(t_ms, 0, 0, 0, 0, 0, 0), 1, 1,
                                         (1, 191)))
        out = _feed(core, stream, k, k + 1)
        assert "SET_ATTITUDE_TARGET" in [m.get_type() for m in out]
    assert core.stats["clock_jumps_held"] == 2 and len(core.events) == events and core.commanding
    # a reordered (older) or duplicated ATTITUDE does not move the clock back either
    core.on_message(AUTOPILOT, _wire(mc.attitude(core.t_s - 0.1, 0.0, 0.0, 0.0), 1, 1, (1, 191)))
    assert core.stats["stale_attitude"] == 1


# -- level (b): over UDP, the real processes ------------------------------------------------------------------


@pytest.mark.slow
def test_udp_fuzz_foreign_formation_holds(tmp_path, corpus):
    # 30 s: 20 s to approach from 6 m off, then 10 s in the band. Since headings became courses the
    # EKF's early range estimate under the paper sensor's 1/r noise runs long (+2.3 m for 5-14 s in
    # seed 1's flight, +0.7 m before; not explained yet), and seed 1 sat 2.0-2.1 m short until 17 s
    r = fuzz.fuzz_udp(tmp_path / "foreign", 10_000, seed=0, identity="foreign", duration_s=30.0, corpus=corpus)
    assert r["fc_exit"] == 0 and r["bridge_exit"] == 0 and r["bridge"]["end_reason"] == "done"
    assert r["injected"] == {"to_fc": 10_000, "to_bridge": 10_000}
    # a lockstep timeout (the bridge late on a loaded 2-core machine) costs one setpoint: allow 5 %
    assert r["fc"]["steps"] == 600 and r["fc"]["lockstep_timeouts"] <= 30 and not r["fc"]["failed"]
    assert r["fc"]["stats"]["set_attitude_target"] >= 570  # the bridge's setpoints, none of another system
    assert r["bridge"]["commands"] >= 600 and r["fc"]["received"]["follower"]["bad"] > 2000
    assert r["steady_state"]["in_band"]


@pytest.mark.slow
def test_udp_fuzz_spoofed_but_signed_formation_holds(tmp_path, corpus):
    r = fuzz.fuzz_udp(tmp_path / "signed", 10_000, seed=1, identity="spoof", duration_s=30.0, corpus=corpus,
                      signed=True)
    assert r["fc_exit"] == 0 and r["bridge_exit"] == 0
    assert r["fc"]["stats"]["set_attitude_target"] >= 570 and r["fc"]["stats"]["denied"] == 0
    assert r["fc"]["signing"]["follower"]["rejected"] > 2000
    assert r["steady_state"]["in_band"]


@pytest.mark.slow
def test_udp_fuzz_spoofed_unsigned_no_crash_no_hang_streams_flow(tmp_path, corpus):
    """Unsigned, spoofs of the legitimate ids are taken as real (as ArduPlane would): the flight
    may be perturbed, but both processes live, the lockstep keeps stepping, telemetry and setpoints
    keep flowing, and no NaN/inf reaches the simulator (its truth log stays finite)."""
    r = fuzz.fuzz_udp(tmp_path / "spoof", 5_000, seed=2, identity="spoof", duration_s=20.0, corpus=corpus)
    assert r["fc_exit"] == 0 and r["bridge_exit"] == 0 and r["bridge"]["end_reason"] == "done"
    assert r["fc"]["steps"] == 400 and r["fc"]["lockstep_timeouts"] <= 20 and not r["fc"]["failed"]
    assert r["bridge"]["ticks"] > 200 and r["bridge"]["commands"] > 50
    assert r["bridge_links"]["autopilot"]["received"] > 1000
    from formation_bridge.commands.simulate import read_truth

    truth = read_truth(tmp_path / "spoof" / "truth.csv")
    assert all(np.all(np.isfinite(v)) for k, v in truth.items() if k != "mode")
