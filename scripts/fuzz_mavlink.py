#!/usr/bin/env python3
"""Fuzz the simulated flight controller and the bridge with random and mutated MAVLink frames
while a legitimate stream runs (issue #8).

    python scripts/fuzz_mavlink.py [--frames 100000] [--seed 0] [--level inprocess|udp|all]
                                   [--tlog RUN/mavlink.tlog] [--json]

The fuzz is :class:`formation_bridge.testing.netfault.FrameMutator` over a corpus of REAL frames: the
traffic of a short ``formation-bridge sim`` flight (its ``mavlink.tlog``, recorded first unless
``--tlog`` is given; frames the bridge sent fuzz the FC, the rest fuzz the bridge), with
mutations of bytes, lengths, CRCs, message and system ids, field values (NaN, inf, float32
extremes, integer limits) with valid CRCs, truncations, concatenations, split frames, MAVLink 1
and signed-flag frames, plus pure random bytes. Two identity modes: ``foreign`` moves every
valid-CRC mutant to a foreign system (it must not change a single decision), ``spoof`` keeps the
legitimate ids (unsigned MAVLink cannot tell those from the real thing: they may perturb the
flight, and must not crash it, hang it or put NaN/inf anywhere).

Levels:

- ``inprocess``: :class:`~formation_bridge.companion.bridge.BridgeCore` behind one pymavlink parser per
  link (as :func:`~formation_bridge.companion.bridge.run_bridge` reads them) and
  :class:`~formation_bridge.sim.flight_controller.FlightController` behind fc_sim's parser and TIMESYNC
  handling, each fed ``--frames`` fuzz datagrams interleaved with a legitimate stream, every
  output packed and checked finite, every setpoint checked finite and inside the envelope;
- ``udp``: the real processes (``python -m formation_bridge.sim.flight_controller`` and ``python -m
  formation_bridge.companion.bridge``) with :class:`~formation_bridge.testing.netfault.FaultyLink` between them,
  which injects ``--frames`` fuzz datagrams into each direction from the legitimate peer's
  address while the formation flies; the FC runs in lockstep with a short barrier timeout.

``tests/test_fuzz.py`` runs the same functions with fewer frames.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np  # noqa: E402

from formation_bridge.commands.simulate import read_json_line, read_truth, truth_window  # noqa: E402
from formation_bridge.companion import codec as mc  # noqa: E402
from formation_bridge.testing import netfault as nf  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# -- what the frames must never carry ------------------------------------------------------------------------


def nonfinite_fields(msg) -> list[str]:
    """Names of the float fields of a pymavlink message that are NaN or inf."""
    bad = []
    for name in msg.get_fieldnames():
        value = getattr(msg, name)
        values = value if isinstance(value, (list, tuple)) else [value]
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            bad.append(name)
    return bad


def bad_data_reason(msg) -> str:
    """A short class for a BAD_DATA's reason (pymavlink's messages carry numbers)."""
    reason = str(getattr(msg, "reason", ""))
    for key, label in (("CRC", "bad_crc"), ("prefix", "bad_prefix"), ("incompat", "bad_incompat_flags"),
                       ("length", "bad_length"), ("signature", "bad_signature"), ("header", "bad_header"),
                       ("unpack", "bad_payload"), ("instantiate", "bad_payload")):
        if key in reason:
            return label
    return "bad_other"


class ParseCounts:
    """What a parser made of the datagrams it was given."""

    def __init__(self) -> None:
        self.datagrams = 0
        self.by_kind: Counter = Counter()

    def take(self, mav, data: bytes) -> list:
        """The messages of one datagram as the bridge's UDP links and fc_sim's endpoints read them
        (:func:`~formation_bridge.companion.codec.parse_datagram`), BAD_DATA counted by reason."""
        self.datagrams += 1
        good = []
        for m in mc.parse_datagram(mav, data):
            kind = m.get_type()
            if kind == "BAD_DATA":
                self.by_kind[bad_data_reason(m)] += 1
            elif kind.startswith("UNKNOWN_"):
                self.by_kind["unknown_msgid"] += 1
            else:
                self.by_kind["parsed"] += 1
                good.append(m)
        return good


# -- the legitimate stream (what fc_sim sends the bridge in one 50 ms step) -----------------------------------


class FormationStream:
    """A steady formation seen by the bridge, encoded with the codec: leader and follower north
    at 24 m/s, the leader 30 m ahead-right (azimuth 45 deg: the follower holds eta_l 225 deg),
    small noise; per step the leader's VFR_HUD + ATTITUDE, its NAV_CONTROLLER_OUTPUT at 4 Hz (the
    airspeed target 24 m/s, so the bridge's leader feed-forward path runs; ArduPlane streams it in
    EXTENDED_STATUS, at a few Hz) and its HEARTBEAT (1 Hz, AUTO, armed), a LANDING_TARGET, and the
    autopilot's HEARTBEAT (1 Hz), its limits' PARAM_VALUEs (once, after the first heartbeat), VFR_HUD and
    ATTITUDE, each in its own datagram as fc_sim sends
    them. Deterministic per seed."""

    DT_S = 0.05
    PARAMETERS = {"AIRSPEED_MIN": 17.5, "AIRSPEED_MAX": 34.0, "ROLL_LIMIT_DEG": 45.0, "PTCH_LIM_MAX_DEG": 25.0,
                  "PTCH_LIM_MIN_DEG": -25.0, "TECS_CLMB_MAX": 4.0, "TECS_SINK_MAX": 4.0}
    """The autopilot's limits it answers (our airframe's, as fc_sim answers them)."""

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng([seed, 0x57])
        self.tx = {"leader": mc.new_mav(mc.LEADER_SYSID, 1), "sensor": mc.new_mav(1, mc.SENSOR_COMPONENT),
                   "autopilot": mc.new_mav(1, 1)}

    def step(self, k: int) -> list[tuple[str, bytes]]:
        t = k * self.DT_S
        n = self.rng.standard_normal(5)
        lead, sensor, ap = self.tx["leader"], self.tx["sensor"], self.tx["autopilot"]
        v_l = 24.0 + 0.1 * n[0]  # broadcast; the leader's airspeed target is 24 m/s
        out = [("leader", mc.pack(mc.heartbeat_autopilot(mc.MODE_AUTO, True), lead))] if k % 20 == 0 else []
        out += [("leader", mc.pack(mc.vfr_hud(v_l, 24.0, 0.0, 0.5, 300.0, 0.0), lead)),
                ("leader", mc.pack(mc.attitude(t, 0.0, 0.0, 0.005 * n[4]), lead))]
        if k % 5 == 0:
            out.append(("leader", mc.pack(mc.nav_controller_output(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 24.0 - v_l), lead)))
        out.append(("sensor", mc.pack(mc.landing_target_body_frd(t, 30.0 + 0.3 * n[1], math.radians(45.0) + 0.01 * n[2],
                                                                 0.005 * n[3]), sensor)))
        if k % 20 == 0:
            out.append(("autopilot", mc.pack(mc.heartbeat_autopilot(mc.MODE_GUIDED, True), ap)))
        if k == 0:  # the answers to the PARAM_REQUEST_READs the bridge sends on the first heartbeat, in its step
            out += [("autopilot", mc.pack(mc.param_value(name, value), ap)) for name, value in self.PARAMETERS.items()]
        out.append(("autopilot", mc.pack(mc.vfr_hud(24.0, 24.0, 0.0, 0.5, 300.0, 0.0), ap)))
        out.append(("autopilot", mc.pack(mc.attitude(t, 0.0, 0.0, 0.0), ap)))
        return out


def make_core():
    from formation_bridge.companion.bridge import make_bridge

    return make_bridge(None, "circle_paper").core


def codec_corpus(steps: int = 200, seed: int = 0) -> tuple[list[bytes], list[bytes]]:
    """(frames to the bridge, frames to the FC): :class:`FormationStream` and what a
    BridgeCore answered it (setpoints, speed/altitude changes, stream requests, heartbeats,
    TIMESYNC answers), plus the FC's other telemetry (SYS_STATUS, NAV_CONTROLLER_OUTPUT,
    COMMAND_ACK, TIMESYNC request), all encoded with the codec."""
    from formation_bridge.companion.bridge import AUTOPILOT, LEADER, SENSOR

    stream, core = FormationStream(seed), make_core()
    rx = {name: mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT) for name in ("autopilot", "sensor", "leader")}
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": LEADER}
    bridge_tx, fc_tx = mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT), mc.new_mav(1, 1)
    to_bridge, to_fc = [], []
    for k in range(steps):
        for link, data in stream.step(k):
            to_bridge.append(data)
            for msg in mc.parse(rx[link], data):
                to_fc += [mc.pack(out, bridge_tx) for _, out in core.on_message(role[link], msg)]
        if k % 20 == 0:
            to_bridge += [mc.pack(m, fc_tx) for m in (
                mc.sys_status(), mc.nav_controller_output(0.1, 0.0, 0.5, 0.4, 80.0, 0.5, -0.2),
                mc.command_ack(43000, mc.RESULT_ACCEPTED, 1, 191), mc.timesync(0, int(k * 5e7) + 1))]
    return to_bridge, to_fc


def tlog_corpus(path: str | Path) -> tuple[list[bytes], list[bytes]]:
    """(frames to the bridge, frames to the FC) of a recorded ``mavlink.tlog`` (the bridge's
    own frames are those from component 191)."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path))
    to_bridge, to_fc = [], []
    while (m := conn.recv_msg()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        (to_fc if m.get_srcComponent() == mc.ONBOARD_COMPUTER_COMPONENT else to_bridge).append(bytes(m.get_msgbuf()))
    conn.close()
    return to_bridge, to_fc


def record_tlog(out: Path, duration_s: float = 10.0) -> Path:
    """A short real flight (``formation-bridge sim``, lockstep, the baseline) -> its mavlink.tlog."""
    from formation_bridge.commands.simulate import run_sim

    summary = run_sim(duration_s=duration_s, out=str(out), plots=False, quiet=True)
    return Path(summary["run_dir"]) / "mavlink.tlog"


def _interleave(rng, n_legit: int, n_fuzz: int) -> list[int]:
    """How many fuzz datagrams go before each of ``n_legit`` legitimate ones (and after the last)."""
    return np.bincount(rng.integers(0, n_legit + 1, size=n_fuzz), minlength=n_legit + 1).tolist()


# -- level (a): in-process ---------------------------------------------------------------------------------------


def fuzz_bridge_core(frames: int = 100_000, seed: int = 0, keep_identity: bool = True,
                     corpus: list[bytes] | None = None, steps: int = 2000, tail_steps: int = 100) -> dict:
    """``frames`` fuzz datagrams (spread over the three links) into a BridgeCore flying
    :class:`FormationStream` for ``steps`` steps, the last ``tail_steps`` of them without fuzz
    (does it recover?). Every message it answers is packed (as the shell sends it) and checked
    finite; its telemetry rows and summary are serialised as the shell does. The same
    legitimate stream without fuzz gives the reference: ``same_setpoints`` is the share of the
    reference's setpoints that the fuzzed core sent identically (``_tail``: in the last steps)."""
    import csv
    import io

    from formation_bridge.companion.bridge import AUTOPILOT, LEADER, SENSOR

    links = ("autopilot", "sensor", "leader")
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": LEADER}
    mutator = nf.FrameMutator(corpus or codec_corpus(seed=seed)[0], seed=seed, keep_identity=keep_identity)
    rng = np.random.default_rng([seed, 0xB1])

    def fly(n_fuzz: int) -> dict:
        stream, core = FormationStream(seed), make_core()
        rx = {name: mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT) for name in links}
        tx = mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT)
        counts, sent, nonfinite = ParseCounts(), Counter(), []
        setpoints: dict[int, float] = {}
        rows = csv.writer(io.StringIO())
        by_step = [stream.step(k) for k in range(steps)]
        legit = [d for step in by_step for d in step]
        fuzzed_part = sum(len(step) for step in by_step[:steps - tail_steps])
        before = _interleave(rng, fuzzed_part, n_fuzz) + [0] * (len(legit) - fuzzed_part)

        def feed(link: str, data: bytes) -> None:
            for msg in counts.take(rx[link], data):
                for _, out in core.on_message(role[link], msg):
                    bad = nonfinite_fields(out)
                    if bad:
                        nonfinite.append(f"{out.get_type()}.{bad}")
                    mc.pack(out, tx)  # what the shell's conn.mav.send does: must not raise
                    sent[out.get_type()] += 1
                    if out.get_type() == "SET_ATTITUDE_TARGET":
                        setpoints[out.time_boot_ms] = out.q[1]
            rows.writerows(core.rows)
            core.rows.clear()

        t0 = time.perf_counter()
        for i, (link, data) in enumerate([*legit, (None, None)]):
            for _ in range(before[i]):
                feed(links[int(rng.integers(3))], mutator.next()[1])
            if link is not None:
                feed(link, data)
        json.dumps(core.summary())  # the shell writes it (NaN would still serialise; it must not raise)
        return {"wall_s": time.perf_counter() - t0, "datagrams": counts.datagrams, "parse": dict(counts.by_kind),
                "sent": dict(sent), "ticks": core.stats["ticks"], "commands": core.stats["commands"],
                "nonfinite_out": nonfinite, "setpoints": setpoints, "core": core}

    clean = fly(0)
    fuzzed = fly(frames)
    ref = clean.pop("setpoints")
    got = fuzzed.pop("setpoints")
    tail_ms = int(round((steps - tail_steps) * FormationStream.DT_S * 1000))
    tail = [t for t in ref if t >= tail_ms]
    core = fuzzed.pop("core")
    clean.pop("core")
    return {"target": "BridgeCore", "identity": "spoof" if keep_identity else "foreign", "fuzz_frames": frames,
            "legit_datagrams": clean["datagrams"], "mutations": dict(mutator.counts), **fuzzed,
            "reference_commands": clean["commands"],
            "same_setpoints": sum(got.get(t) == q for t, q in ref.items()) / max(len(ref), 1),
            "tail_steps": tail_steps, "commanded_in_tail": sum(t in got for t in tail) / max(len(tail), 1),
            "same_setpoints_in_tail": sum(got.get(t) == ref[t] for t in tail) / max(len(tail), 1),
            "commanding_at_end": core.commanding, "reason_at_end": core.reason,
            "ignored": core.stats["ignored"], "nonfinite_skipped": core.stats["nonfinite_skipped"],
            "estimator": core.estimator.stats._asdict()}


class _Own:
    """A point-mass follower under the FC's setpoints (enough to move OwnState around)."""

    def __init__(self) -> None:
        self.n = self.e = 0.0
        self.up = 300.0
        self.course = 0.0
        self.v = 24.0

    def state(self):
        from formation_bridge.sim.flight_controller import OwnState

        return OwnState(self.n, self.e, self.up, self.course, self.v)

    def step(self, sp, dt: float) -> None:
        self.v += max(-2.0 * dt, min(2.0 * dt, sp.airspeed_mps - self.v))
        self.up += max(-4.0 * dt, min(4.0 * dt, sp.altitude_up_m - self.up))
        self.course = (self.course + 9.80665 * math.tan(sp.roll_rad) / self.v * dt) % (2 * math.pi)
        self.n += self.v * math.cos(self.course) * dt
        self.e += self.v * math.sin(self.course) * dt


def fuzz_flight_controller(frames: int = 100_000, seed: int = 0, keep_identity: bool = True,
                           corpus: list[bytes] | None = None, steps: int = 2000) -> dict:
    """``frames`` fuzz datagrams into the simulated ArduPlane's FlightController, through fc_sim's
    parser and TIMESYNC handling (``FcSim._poll``), while a legitimate bridge streams roll
    setpoints at 20 Hz and a speed/altitude change every second. Every reply is packed and
    checked finite; every step's setpoints (what goes to JSBSim) are checked finite and inside
    the envelope, and the telemetry fc_sim builds from them is encoded (the codec refuses NaN)."""
    from formation_bridge.physics.airframe import load_airframe
    from formation_bridge.sim.flight_controller import FcParams, FlightController

    env = load_airframe("aerosonde").envelope
    mutator = nf.FrameMutator(corpus or codec_corpus(seed=seed)[1], seed=seed, keep_identity=keep_identity)
    rng = np.random.default_rng([seed, 0xFC])
    own = _Own()
    fc = FlightController(FcParams(env, airspeed_cruise_mps=24.0), 0.0, own.state())
    rx, fc_tx, bridge_tx = mc.new_mav(1, 1), mc.new_mav(1, 1), mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT)
    counts, replies, violations = ParseCounts(), Counter(), []
    honoured = mode_changes = 0
    per_step = _interleave(rng, steps, frames)
    t_s = 0.0

    def poll(data: bytes) -> None:
        for msg in counts.take(rx, data):
            out = []
            if msg.get_type() == "TIMESYNC":  # FcSim._poll: requests answered with sim time, answers compared
                if msg.tc1 == 0:
                    out.append(mc.timesync(int(round(t_s * 1e9)) + 1, msg.ts1))
            else:
                out = fc.handle(msg, t_s, own.state())
            for reply in out:
                bad = nonfinite_fields(reply)
                if bad:
                    violations.append(f"reply {reply.get_type()}.{bad}")
                mc.pack(reply, fc_tx)
                replies[reply.get_type()] += 1

    t0 = time.perf_counter()
    for k in range(steps):
        t_s = k * 0.05
        roll = math.radians(30.0 * math.sin(0.3 * t_s))
        legit = [mc.pack(mc.set_attitude_target_roll(t_s, 1, roll), bridge_tx)]
        if k % 20 == 0:
            legit += [mc.pack(mc.change_speed(1, 22.0 + 4.0 * math.sin(0.1 * t_s)), bridge_tx),
                      mc.pack(mc.change_altitude(1, 300.0 + 10.0 * math.sin(0.05 * t_s),
                                                   frame=mc.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT), bridge_tx)]
        legit.append(mc.pack(mc.timesync(1, int(t_s * 1e9) + 1), bridge_tx))
        mode = fc.mode
        for _ in range(per_step[k]):
            poll(mutator.next()[1])
        for data in legit:
            poll(data)
        if fc.mode != mode:
            mode_changes += 1
        if fc.mode == mc.MODE_GUIDED and fc.forced_roll_t_s == t_s and abs(fc.forced_roll_rad - roll) < 1e-6:
            honoured += 1
        sp = fc.setpoints(t_s, own.state(), 0.05)
        if not all(math.isfinite(v) for v in sp[:3]):
            violations.append(f"t {t_s:.2f}: setpoint {sp}")
        elif not (abs(sp.roll_rad) <= env.roll_limit_rad + 1e-9
                  and env.airspeed_min_mps - 1e-9 <= sp.airspeed_mps <= env.airspeed_max_mps + 1e-9):
            violations.append(f"t {t_s:.2f}: setpoint outside the envelope {sp}")
        else:
            own.step(sp, 0.05)
            s = own.state()
            mc.pack(mc.nav_controller_output(sp.roll_rad, 0.0, s.course_rad, 0.0, 100.0, sp.altitude_up_m - s.up_m,
                                             sp.airspeed_mps - s.airspeed_mps), fc_tx)
            mc.pack(mc.heartbeat_autopilot(fc.mode, fc.armed), fc_tx)
            fc.due_streams(int(round(t_s * 1e6)))
    return {"target": "FlightController", "identity": "spoof" if keep_identity else "foreign", "fuzz_frames": frames,
            "steps": steps, "wall_s": time.perf_counter() - t0, "datagrams": counts.datagrams,
            "parse": dict(counts.by_kind), "mutations": dict(mutator.counts), "replies": dict(replies),
            "fc": dict(fc.stats), "legit_setpoints_honoured": honoured / steps, "mode_changes": mode_changes,
            "mode_at_end": mc.MODE_NAMES.get(fc.mode, fc.mode),
            "stream_intervals_us_at_end": {str(k): v for k, v in fc.intervals_us.items()},
            "violations": violations[:20], "n_violations": len(violations)}


# -- level (b): over UDP, real processes -----------------------------------------------------------------------



class SimClock:
    """A FaultyLink tap that reads the simulated FC's clock off its own ATTITUDE (follower link, down)."""

    def __init__(self) -> None:
        self.rx = mc.new_mav(255, 0)
        self.t_s = 0.0

    def __call__(self, link: str, direction: str, data: bytes) -> None:
        if link == "follower" and direction == nf.DOWN:
            for m in mc.parse_datagram(self.rx, data):
                if m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1:
                    self.t_s = max(self.t_s, m.time_boot_ms / 1000.0)


def steady_state(truth_csv: Path, window_s: float = 10.0) -> dict:
    """:func:`~formation_bridge.commands.simulate.truth_window` over the last ``window_s`` of a truth log."""
    truth = read_truth(truth_csv)
    return truth_window(truth, float(truth["t_s"][-1]) - window_s)



def fuzz_udp(workdir: Path, frames: int, seed: int = 0, identity: str = "foreign", duration_s: float = 60.0,
             corpus: tuple[list[bytes], list[bytes]] | None = None, signed: bool = False,
             timeout_s: float = 600.0) -> dict:
    """One flight of the real processes (fc_sim in lockstep with a 50 ms barrier timeout, the
    bridge flying the classical baseline) with :class:`~formation_bridge.testing.netfault.FaultyLink`
    between them injecting ``frames`` fuzz datagrams into the FC's follower port (from the
    bridge's address) and ``frames`` into the bridge's three links (from the FC's), spread over
    the flight by the FC's clock. ``identity``: "none" (a reference flight, no fuzz), "foreign"
    or "spoof" (:class:`~formation_bridge.testing.netfault.FrameMutator`'s ``keep_identity``);
    ``signed``: both processes sign and check with one key (the fuzzer has none)."""
    workdir.mkdir(parents=True, exist_ok=True)
    scenario = workdir / "near_circle.yaml"
    nf.write_near_scenario(scenario, duration_s)
    extra: list[str] = []
    if signed:
        key = workdir / "fuzz.key"
        key.write_text(nf.TEST_KEY_HEX + "\n")
        key.chmod(0o600)
        extra = ["--signing-key", str(key)]
    to_bridge, to_fc = corpus or codec_corpus(seed=seed)
    n = 0 if identity == "none" else frames
    keep = identity == "spoof"
    t0 = time.perf_counter()
    # all fuzz made before the flight: the injection loop only sends (it must keep up with lockstep)
    fc_fuzz = nf.FrameMutator(to_fc, seed=seed, keep_identity=keep)
    br_fuzz = nf.FrameMutator(to_bridge, seed=seed + 1, keep_identity=keep)
    rng = np.random.default_rng([seed, 0x0D])
    up = [fc_fuzz.next()[1] for _ in range(n)]
    down = [(("follower", "leader", "sensor")[int(rng.integers(3))], br_fuzz.next()[1]) for _ in range(n)]
    gen_s = time.perf_counter() - t0
    env = {**os.environ, "MAVLINK20": "1", "PYTHONWARNINGS": "ignore"}
    fc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario", str(scenario),
                           "--seed", str(seed), "--duration", repr(duration_s), "--truth-log",
                           str(workdir / "truth.csv"), "--lockstep-timeout", "0.05", *extra],
                          stdout=subprocess.PIPE, stderr=open(workdir / "fc_sim.log", "w"), text=True, env=env)
    bridge = None
    clock = SimClock()
    done = None
    try:
        ready = read_json_line(fc, 60.0)
        assert ready and ready.get("event") == "ready", ready
        with nf.FaultyLink(ready["ports"], seed=seed, tap=clock) as link:
            url = "udpout:127.0.0.1:{}".format
            bridge = subprocess.Popen(
                [sys.executable, "-m", "formation_bridge.companion.bridge", "--connect", url(link.ports["follower"]),
                 "--leader", url(link.ports["leader"]), "--sensor", url(link.ports["sensor"]), "--scenario",
                 str(scenario), "--until", repr(duration_s), "--idle-timeout", "10", "--log", str(workdir / "run"),
                 *extra], stdout=subprocess.PIPE, stderr=open(workdir / "bridge.log", "w"), text=True, env=env)
            sent_up = sent_down = 0
            fly0 = time.perf_counter()
            spread_s = max(duration_s - 1.0, 1.0)
            while done is None:
                if time.perf_counter() - fly0 > timeout_s:
                    raise TimeoutError(f"no 'done' from the simulated FC after {timeout_s:g} s: hung?")
                target = int(n * min(1.0, clock.t_s / spread_s))
                while sent_up < target:
                    link.inject("follower", nf.UP, up[sent_up])
                    sent_up += 1
                while sent_down < target:
                    name, data = down[sent_down]
                    link.inject(name, nf.DOWN, data)
                    sent_down += 1
                try:
                    line = read_json_line(fc, 0.002)
                except EOFError:
                    raise RuntimeError(f"the simulated FC exited with {fc.wait(5)} (see {workdir}/fc_sim.log)"
                                       ) from None
                if line and line.get("event") == "done":
                    done = line
            fly_s = time.perf_counter() - fly0
            out, _ = bridge.communicate(timeout=30)
            fc.wait(30)  # it has said "done" and is exiting: let it (a loaded CI machine may take seconds)
            link_stats = link.stats.as_dict()
    finally:
        for proc in (fc, bridge):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait(10)
    lines = out.strip().splitlines()
    bridge_summary = json.loads(lines[-1]) if lines else {}
    links = bridge_summary.get("links") or {}
    return {
        "level": "udp", "identity": identity, "signed": signed, "fuzz_frames_per_target": n,
        "injected": {"to_fc": sent_up, "to_bridge": sent_down}, "proxy": link_stats,
        "mutations_to_fc": dict(fc_fuzz.counts), "mutations_to_bridge": dict(br_fuzz.counts),
        "generate_s": gen_s, "flight_wall_s": fly_s, "sim_t_s": done.get("t_s"),
        "fc_exit": fc.wait(10), "bridge_exit": bridge.returncode,
        "fc": {"failed": done.get("failed"), "end_reason": done.get("end_reason"),
               "lockstep_timeouts": done.get("lockstep_timeouts"), "steps": done.get("steps"),
               "received": done.get("received"), "stats": done.get("fc"), "signing": done.get("signing")},
        "bridge": {k: bridge_summary.get(k) for k in ("end_reason", "ticks", "commands", "nonfinite_skipped",
                                                       "ignored", "stale_attitude", "clock_jumps_held", "denied",
                                                       "fixes", "fixes_fused")},
        "bridge_links": {name: {k: v.get(k) for k in ("received", "bad", "sent", "signing")}
                         for name, v in links.items()},
        "bridge_events": len(bridge_summary.get("events") or []),
        "steady_state": steady_state(workdir / "truth.csv"),
    }


def _report(results: list[dict]) -> str:
    lines = ["", "| level | target | identity | fuzz frames | parsed / bad CRC / bad prefix / bad flags / unknown id "
             "| outcome |", "|---|---|---|---|---|---|"]
    for r in results:
        if r.get("level") == "udp":
            rx = (r["fc"]["received"] or {}).get("follower", {})
            bl = r["bridge_links"]
            ss = r["steady_state"]
            outcome = (f"FC exit {r['fc_exit']}, bridge exit {r['bridge_exit']}; lockstep timeouts "
                       f"{r['fc']['lockstep_timeouts']}; FC took {r['fc']['stats']['set_attitude_target']} setpoints, "
                       f"bridge {r['bridge']['commands']} commands in {r['bridge']['ticks']} ticks; last 10 s e_r "
                       f"RMS {ss['e_r_m_rms']:.2f} m, e_eta RMS {ss['e_eta_deg_rms']:.2f} deg, "
                       f"{'in band' if ss['in_band'] else 'OUT of band'}; {r['flight_wall_s']:.0f} s wall")
            sign = " signed" if r["signed"] else ""
            print_rx = (f"FC follower port: {rx.get('datagrams')} datagrams, {rx.get('parsed')} frames parsed, "
                        f"{rx.get('bad')} refused; bridge links: "
                        + ", ".join(f"{k} {v['received']} parsed / {v['bad']} refused" for k, v in bl.items()))
            lines.append(f"| udp | fc_sim + bridge | {r['identity']}{sign} | {r['injected']['to_fc']:,} to the FC, "
                         f"{r['injected']['to_bridge']:,} to the bridge | {print_rx} | {outcome} |")
            continue
        p = r["parse"]
        counts = " / ".join(str(p.get(k, 0)) for k in ("parsed", "bad_crc", "bad_prefix", "bad_incompat_flags",
                                                         "unknown_msgid"))
        if r["target"] == "BridgeCore":
            outcome = (f"{r['commands']} of {r['reference_commands']} setpoints sent, "
                       f"{100 * r['same_setpoints']:.1f} % identical to the fuzz-free run; after the fuzz "
                       f"{100 * r['commanded_in_tail']:.0f} % of ticks commanded; non-finite out: "
                       f"{len(r['nonfinite_out'])}; {r['nonfinite_skipped']} ticks skipped on non-finite values")
        else:
            outcome = (f"legit setpoints honoured {100 * r['legit_setpoints_honoured']:.1f} %; "
                       f"{r['fc']['set_attitude_target']} SET_ATTITUDE_TARGET taken, {r['fc']['denied']} commands "
                       f"refused; setpoint violations (non-finite / outside the envelope): {r['n_violations']}")
        lines.append(f"| in-process | {r['target']} | {r['identity']} | {r['fuzz_frames']:,} | {counts} | {outcome} "
                     f"({r['wall_s']:.1f} s) |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=100_000, help="fuzz datagrams per target (default 100000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--level", choices=("inprocess", "udp", "all"), default="all")
    p.add_argument("--duration", type=float, default=60.0, help="UDP flights: FC seconds (lockstep)")
    p.add_argument("--tlog", help="a recorded mavlink.tlog for the corpus (default: record a 10 s sim first)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    import warnings

    warnings.simplefilter("ignore", RuntimeWarning)  # numpy on spoofed inf/0 inputs (refused: what is tested)
    results = []
    with tempfile.TemporaryDirectory(prefix="fuzz_mavlink_") as tmp:
        tlog = Path(a.tlog) if a.tlog else record_tlog(Path(tmp) / "corpus")
        corpus = tlog_corpus(tlog)
        sys.stderr.write(f"corpus: {len(corpus[0])} frames to the bridge, {len(corpus[1])} to the FC ({tlog})\n")
        if a.level in ("inprocess", "all"):
            for keep in (False, True):
                results.append(fuzz_bridge_core(a.frames, a.seed, keep, corpus[0]))
                results.append(fuzz_flight_controller(a.frames, a.seed, keep, corpus[1]))
                sys.stderr.write(f"in-process, {'spoof' if keep else 'foreign'}: done\n")
        if a.level in ("udp", "all"):
            for identity, signed in (("none", False), ("foreign", False), ("spoof", False), ("spoof", True)):
                results.append(fuzz_udp(Path(tmp) / f"{identity}{'_signed' if signed else ''}", a.frames, a.seed,
                                        identity, a.duration, corpus, signed))
                sys.stderr.write(f"udp, {identity}{' signed' if signed else ''}: done\n")
    if a.json:
        print(json.dumps(results, indent=1))
    else:
        print(f"seed {a.seed}; load average {os.getloadavg()[0]:.2f}")
        print(_report(results))
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
