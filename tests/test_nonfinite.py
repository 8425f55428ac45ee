"""Numbers never poison (issue #8): NaN, inf and float32 extremes in any measurement, telemetry
field or policy output never reach the wire (every frame the bridge sends is finite and packs)
nor the simulated FC's setpoints to JSBSim (a SET_ATTITUDE_TARGET / COMMAND_INT carrying them is
refused). Property-based: hypothesis picks the message, the field, the value and the moment.
"""

import importlib.util
import io
import math
import socket
import sys
import threading
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_bridge.companion import codec as mc
from formation_bridge.companion.bridge import AUTOPILOT, LEADER, SENSOR, BridgeCore, Command, Controller
from formation_bridge.physics.airframe import load_airframe
from formation_bridge.sim.flight_controller import FcParams, FlightController, OwnState

_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "fuzz_mavlink.py"
_spec = importlib.util.spec_from_file_location("fuzz_mavlink", _SCRIPT)
fuzz = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("fuzz_mavlink", fuzz)
_spec.loader.exec_module(fuzz)

ENV = load_airframe("aerosonde").envelope
M = mc.mavlink
ROLE = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": LEADER}

POISON = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, mc.FLOAT32_MAX, -mc.FLOAT32_MAX, 1e30, -1e30, 0.0, -0.0,
                     1.4e-45, -1.0, 1e6]),
    st.floats(allow_nan=True, allow_infinity=True, width=32))
"""What a float field of a frame can carry: anything a float32 can hold."""

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy on inf/NaN inputs: refused, tested


def _assert_finite_and_packs(out, tx) -> None:
    for _, msg in out:
        assert fuzz.nonfinite_fields(msg) == [], f"{msg.get_type()} carries {fuzz.nonfinite_fields(msg)}"
        for name in msg.get_fieldnames():
            v = getattr(msg, name)
            for x in v if isinstance(v, list) else [v]:
                if isinstance(x, float):
                    assert abs(x) <= mc.FLOAT32_MAX
        mc.pack(msg, tx)


class Flight:
    """A BridgeCore in a steady formation (:class:`fuzz_mavlink.FormationStream`), commanding."""

    _template = None

    def __init__(self) -> None:
        if Flight._template is None:
            Flight._template = fuzz.make_core()
        t = Flight._template
        self.core = BridgeCore(t.cfg, t.controller)  # the baseline is stateless: shared
        self.stream = fuzz.FormationStream(0)
        self.rx = {n: mc.new_mav(1, 191) for n in ROLE}
        self.tx = mc.new_mav(1, 191)
        self.k = 0
        self.setpoints = 0
        for _ in range(40):
            self.step()
        assert self.core.commanding
        # the leader's airspeed target reaches the controller (its autopilot flies one, and it is fresh)
        assert self.core._leader_flies_target_s is not None and "airspeed_target_s" in self.core.leader

    def feed(self, link: str, frame: bytes) -> None:
        for msg in mc.parse(self.rx[link], frame):
            out = self.core.on_message(ROLE[link], msg)
            _assert_finite_and_packs(out, self.tx)
            self.setpoints += sum(m.get_type() == "SET_ATTITUDE_TARGET" for _, m in out)

    def step(self, inject=None) -> None:
        """One 50 ms step of the legitimate stream; ``inject(link, kind)`` -> a frame to put before
        the legitimate frame of that kind."""
        for link, data in self.stream.step(self.k):
            if inject is not None:
                kind = mc.parse(mc.new_mav(1, 191), data)[0].get_type()
                extra = inject(link, kind)
                if extra is not None:
                    self.feed(link, extra)
            self.feed(link, data)
        self.k += 1


def _frame(message, sysid: int, compid: int) -> bytes:
    return mc.pack(message, mc.new_mav(sysid, compid))


# Each telemetry input the bridge reads, with the poisoned message built from raw pymavlink (the
# codec's builders refuse NaN, a wire does not): (link, kind it precedes, builder(values) -> frame).
TELEMETRY = {
    "own ATTITUDE": ("autopilot", "ATTITUDE", 6, lambda k, v: _frame(
        M.MAVLink_attitude_message(int(50 * k), *v), 1, 1)),
    "own VFR_HUD": ("autopilot", "ATTITUDE", 4, lambda k, v: _frame(
        M.MAVLink_vfr_hud_message(v[0], v[1], 0, 50, v[2], v[3]), 1, 1)),
    "LANDING_TARGET": ("sensor", "LANDING_TARGET", 8, lambda k, v: _frame(
        M.MAVLink_landing_target_message(int(50_000 * k), 0, M.MAV_FRAME_BODY_FRD, v[0], v[1], v[2], 0.0, 0.0,
                                         v[3], v[4], v[5], (v[6], v[7], 0.0, 0.0), 0, 1), 1, 100)),
    "leader ATTITUDE": ("leader", "ATTITUDE", 6, lambda k, v: _frame(
        M.MAVLink_attitude_message(int(50 * k), *v), 2, 1)),
    "leader VFR_HUD": ("leader", "ATTITUDE", 4, lambda k, v: _frame(
        M.MAVLink_vfr_hud_message(v[0], v[1], 0, 50, v[2], v[3]), 2, 1)),
    # (before the leader's ATTITUDE: its own NAV_CONTROLLER_OUTPUT comes at 4 Hz, so the poison is the
    # latest the bridge has at the next ticks)
    "leader NAV_CONTROLLER_OUTPUT": ("leader", "ATTITUDE", 5, lambda k, v: _frame(
        M.MAVLink_nav_controller_output_message(v[0], v[1], 0, 0, 0, v[2], v[3], v[4]), 2, 1)),
}


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(which=st.sampled_from(sorted(TELEMETRY)), data=st.data(), at=st.integers(0, 9), repeat=st.integers(1, 5))
def test_poisoned_telemetry_never_reaches_the_wire_and_the_bridge_recovers(which, data, at, repeat):
    """A poisoned input (any field of it: hypothesis picks which, and a NaN/inf/extreme value for
    each) for ``repeat`` steps in a steady formation: every frame the bridge sends stays finite
    and packable, and once the poison stops it commands again."""
    link, before, n_fields, build = TELEMETRY[which]
    base = [0.0] * n_fields
    if which.endswith("VFR_HUD"):
        base = [24.0, 24.0, 300.0, 0.0]
    elif which == "LANDING_TARGET":
        base = [0.785, 0.0, 30.0, 21.2, 21.2, 0.0, 1.0, 0.0]
    fields = data.draw(st.lists(st.integers(0, n_fields - 1), min_size=1, max_size=n_fields, unique=True))
    values = list(base)
    for i in fields:
        values[i] = data.draw(POISON)
    flight = Flight()
    for _ in range(at):
        flight.step()
    for _ in range(repeat):
        k = flight.k

        def inject(lk, kind, k=k):
            return build(k, values) if (lk, kind) == (link, before) else None

        flight.step(inject)
    clean_from = flight.setpoints
    for _ in range(80):  # 4 s of the clean stream
        flight.step()
    assert flight.setpoints > clean_from, "never commanded again after the poison stopped"
    assert flight.core.commanding


@settings(max_examples=150, deadline=None)
@given(action=st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3),
       command_nan=st.booleans())
def test_policy_output_never_reaches_the_wire_unless_finite_and_clamped(action, command_nan):
    """Whatever the policy outputs (NaN, inf, huge actions) and even if its scaling is broken (a
    NaN command from a finite action): the setpoints on the wire are finite and inside the envelope."""

    class Wild(Controller):
        features = ("rho", "eta_l", "eta_f", "V_l", "V_f", "phi_l", "xi_f")
        action_size = 3
        name = "wild"

        def act(self, obs, inputs):
            return np.array(action)

        def command(self, a):
            if command_nan:
                return Command(math.nan, float(a[1]), None)
            return Command(20.0 + 10.0 * float(a[0]), 0.6 * float(a[1]), 50.0 * float(a[2]))

    flight = Flight()
    flight.core.controller = Wild()
    flight.core.prev_action = np.zeros(3)
    sent = []
    for _ in range(3):
        for link, data in flight.stream.step(flight.k):
            for msg in mc.parse(flight.rx[link], data):
                out = flight.core.on_message(ROLE[link], msg)
                _assert_finite_and_packs(out, flight.tx)
                sent += [m for _, m in out]
        flight.k += 1
    finite = all(math.isfinite(a) for a in action) and not command_nan
    rolls = [mc.decode_set_attitude_target(m).roll_rad for m in sent if m.get_type() == "SET_ATTITUDE_TARGET"]
    speeds = [m.param2 for m in sent if m.get_type() == "COMMAND_INT" and m.command == 43000]
    if finite:
        assert len(rolls) == 3
        assert all(abs(r) <= ENV.roll_limit_rad + 1e-6 for r in rolls)
        assert all(ENV.airspeed_min_mps <= v <= ENV.airspeed_max_mps for v in speeds)
    else:
        assert rolls == [] and flight.core.stats["nonfinite_skipped"] == 3


# -- the simulated FC -----------------------------------------------------------------------------------------


def _fc():
    own = OwnState(0.0, 0.0, 300.0, 0.0, 24.0)
    return FlightController(FcParams(ENV, airspeed_cruise_mps=24.0), 0.0, own), own


def _wired(message):
    return mc.parse(mc.new_mav(1, 1), _frame(message, 1, 191))[0]


def _check_setpoints(fc, own, t_s) -> None:
    sp = fc.setpoints(t_s, own, 0.05)
    assert all(math.isfinite(v) for v in sp[:3]), sp
    assert abs(sp.roll_rad) <= ENV.roll_limit_rad + 1e-9
    assert ENV.airspeed_min_mps <= sp.airspeed_mps <= ENV.airspeed_max_mps
    mc.pack(mc.nav_controller_output(sp.roll_rad, 0.0, 0.0, 0.0, 10.0, sp.altitude_up_m - own.up_m,
                                     sp.airspeed_mps - own.airspeed_mps), mc.new_mav(1, 1))


@settings(max_examples=300, deadline=None)
@given(q=st.lists(POISON, min_size=4, max_size=4), mask=st.sampled_from([198, 7, 71, 0, 128, 255]),
       thrust=POISON, rates=st.lists(POISON, min_size=3, max_size=3))
def test_fc_set_attitude_target_with_nonfinite_fields_never_reaches_jsbsim(q, mask, thrust, rates):
    fc, own = _fc()
    fc.handle(_wired(mc.set_attitude_target_roll(0.0, 1, math.radians(10))), 0.0, own)
    fc.handle(_wired(M.MAVLink_set_attitude_target_message(50, 1, 1, mask, q, *rates, thrust)), 0.05, own)
    _check_setpoints(fc, own, 0.05)
    roll = mc.quaternion_to_euler(q)[0]
    if not math.isfinite(roll):  # refused: the previous (finite) override holds
        assert fc.forced_roll_rad == pytest.approx(math.radians(10))


@settings(max_examples=300, deadline=None)
@given(command=st.sampled_from([43000, 43001]), params=st.lists(POISON, min_size=4, max_size=4), z=POISON,
       frame=st.sampled_from([M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 6, 0]))
def test_fc_command_int_with_nonfinite_params_is_refused(command, params, z, frame):
    fc, own = _fc()
    (ack,) = fc.handle(_wired(M.MAVLink_command_int_message(1, 1, frame, command, 0, 0, *params, 0, 0, z)), 0.0, own)
    used = (params[0], params[1]) if command == 43000 else (z,)
    if not all(math.isfinite(v) for v in used):
        assert ack.result != mc.RESULT_ACCEPTED
    _check_setpoints(fc, own, 0.05)
    assert math.isfinite(fc.target_airspeed_mps) and math.isfinite(fc.target_altitude_up_m)
    assert math.isfinite(fc.airspeed_accel_mps2) and math.isfinite(fc.altitude_rate_mps)


@settings(max_examples=200, deadline=None)
@given(command=st.sampled_from([511, 176, 400, 178]), params=st.lists(POISON, min_size=7, max_size=7))
def test_fc_command_long_with_nonfinite_params_never_crashes(command, params):
    fc, own = _fc()
    (ack,) = fc.handle(_wired(M.MAVLink_command_long_message(1, 1, command, 0, *params)), 0.0, own)
    assert ack.result in mc.RESULT_NAMES
    _check_setpoints(fc, own, 0.05)
    fc.due_streams(100_000)


@pytest.mark.slow
def test_fc_sim_process_feeds_jsbsim_only_finite_setpoints_under_poisoned_commands(tmp_path):
    """The simulated FC itself (JSBSim twin, its sockets and lockstep), a client streaming
    SET_ATTITUDE_TARGET / COMMAND_INT / COMMAND_LONG with NaN, inf and float32 extremes: every
    roll, airspeed and altitude handed to the world step is finite."""
    from formation_bridge.sim.flight_controller import FcSim, FcSimConfig

    sim = FcSim(FcSimConfig(duration_s=3.0, lockstep_timeout_s=0.2, start_timeout_s=10.0), out=io.StringIO())
    inputs = []
    step = sim.world.step

    def recording_step(roll, airspeed, altitude):
        inputs.append((float(roll[0]), float(airspeed[0]), float(altitude[0])))
        return step(roll, airspeed, altitude)

    sim.world.step = recording_step
    result = {}
    runner = threading.Thread(target=lambda: result.update(sim.run()), daemon=True)
    runner.start()
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2.0)
    tx = mc.new_mav(1, 191)
    rx = mc.new_mav(1, 191)
    rng = np.random.default_rng(0)
    bad = [math.nan, math.inf, -math.inf, mc.FLOAT32_MAX, -mc.FLOAT32_MAX]
    try:
        client.sendto(mc.pack(mc.heartbeat_companion(), tx), ("127.0.0.1", sim.follower_ep.port))
        while runner.is_alive():
            try:
                data = client.recv(65535)
            except TimeoutError:
                continue
            for msg in mc.parse(rx, data):
                if msg.get_type() != "TIMESYNC" or msg.tc1 != 0:
                    continue
                v = [float(rng.choice(bad)) for _ in range(8)]
                for poisoned in (M.MAVLink_set_attitude_target_message(msg.ts1 // 1_000_000, 1, 1, 198,
                                                                       v[:4], 0, 0, 0, v[4]),
                                 M.MAVLink_command_int_message(1, 1, 0, 43000, 0, 0, v[5], v[6], v[7], 0, 0, 0, 0),
                                 M.MAVLink_command_int_message(1, 1, 0, 43001, 0, 0, 0, 0, v[7], 0, 0, 0, v[6]),
                                 M.MAVLink_command_long_message(1, 1, 511, 0, v[0], v[1], 0, 0, 0, 0, 0)):
                    client.sendto(mc.pack(poisoned, tx), ("127.0.0.1", sim.follower_ep.port))
                client.sendto(mc.pack(mc.timesync(1, msg.ts1), tx), ("127.0.0.1", sim.follower_ep.port))
        runner.join(10)
    finally:
        client.close()
    assert result and result["steps"] == 60 and not result["failed"]
    assert len(inputs) == 60 and all(math.isfinite(x) for row in inputs for x in row)
    assert result["fc"]["denied"] > 0 and result["lockstep_timeouts"] <= 2


def test_codec_builders_refuse_nan_inf_and_beyond_float32():
    for bad in (math.nan, math.inf, -math.inf, 1e39, -1e39):
        for build in (lambda v: mc.set_attitude_target_roll(0.0, 1, v), lambda v: mc.change_speed(1, v),
                      lambda v: mc.change_altitude(1, v), lambda v: mc.attitude(1.0, v, 0, 0),
                      lambda v: mc.vfr_hud(v, 0, 0, 0, 0, 0), lambda v: mc.landing_target_body_frd(1.0, v, 0, 0)):
            with pytest.raises(mc.NonFiniteFieldError), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                build(bad)
    assert mc.wire_finite(mc.FLOAT32_MAX) and not mc.wire_finite(mc.FLOAT32_MAX * 1.0000001)
