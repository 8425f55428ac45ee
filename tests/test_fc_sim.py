"""The simulated flight controllers as a real process on loopback UDP: ArduPlane GUIDED semantics."""

import json
import math
import os
import socket
import subprocess
import sys

import pytest

from formation_bridge.companion import codec as mc

os.environ.setdefault("MAVLINK20", "1")


def start_fc(*extra):
    proc = subprocess.Popen([sys.executable, "-m", "formation_bridge.sim.flight_controller", "--scenario",
                             "circle_paper",
                             "--duration", "30", "--seed", "3", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ready = json.loads(proc.stdout.readline())
    assert ready["event"] == "ready", ready
    return proc, ready["ports"]


def stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(5)
        except subprocess.TimeoutExpired:
            proc.kill()
    proc.stdout.close()
    proc.stderr.close()


class LockstepClient:
    """A minimal companion on raw sockets + the codec: answers the FC's TIMESYNC to advance it."""

    def __init__(self, ports):
        self.socks = {}
        for name in ("leader", "sensor", "follower"):  # follower last: the FC starts when it hears it
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.connect(("127.0.0.1", ports[name]))
            s.settimeout(5.0)
            self.socks[name] = s
        self.tx = mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT)
        self.rx = {n: mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT) for n in self.socks}
        for s in self.socks.values():
            s.send(mc.pack(mc.heartbeat_companion(), self.tx))
        self.queue = []

    def send(self, msg):
        self.queue.append(msg)

    def _drain(self, name):
        s, out = self.socks[name], []
        s.setblocking(False)
        try:
            while True:
                out.extend((name, m) for m in mc.parse(self.rx[name], s.recv(65535)))
        except BlockingIOError:
            pass
        finally:
            s.settimeout(5.0)
        return out

    def step(self):
        """Messages of one world step (all links); then send the queue and release the FC."""
        got = []
        while True:
            data = self.socks["follower"].recv(65535)
            got.extend(self._drain("leader") + self._drain("sensor"))
            for m in mc.parse(self.rx["follower"], data):
                got.append(("follower", m))
                if m.get_type() == "TIMESYNC" and m.tc1 == 0:
                    for q in self.queue:
                        self.socks["follower"].send(mc.pack(q, self.tx))
                    self.queue = []
                    self.socks["follower"].send(mc.pack(mc.timesync(1, m.ts1), self.tx))
                    return got

    def steps(self, n):
        out = []
        for _ in range(n):
            out.extend(self.step())
        return out


def of(got, kind, link="follower"):
    return [m for name, m in got if name == link and m.get_type() == kind]


@pytest.fixture(scope="module")
def fc():
    proc, ports = start_fc()
    client = LockstepClient(ports)
    yield client
    stop(proc)


def test_heartbeat_and_default_streams(fc):
    got = fc.steps(25)
    hb = [mc.decode_heartbeat(m) for m in of(got, "HEARTBEAT")]
    assert hb and hb[0].is_autopilot and hb[0].custom_mode == mc.MODE_GUIDED and hb[0].armed
    assert hb[0].mav_type == mc.mavlink.MAV_TYPE_FIXED_WING
    assert of(got, "HEARTBEAT")[0].get_srcSystem() == 1
    leader = of(got, "ATTITUDE", "leader")
    assert leader and all(m.get_srcSystem() == 2 for m in leader)
    fixes = of(got, "LANDING_TARGET", "sensor")
    assert len(fixes) >= 20 and all(m.frame == mc.mavlink.MAV_FRAME_BODY_FRD and m.position_valid for m in fixes)


def test_message_interval_floor_and_ack(fc):
    fc.send(mc.set_message_interval(1, mc.MSG_ID_ATTITUDE, 0.010))
    fc.send(mc.set_message_interval(1, 12345, 0.1))
    got = fc.steps(2)
    acks = of(got, "COMMAND_ACK")
    assert [a.result for a in acks] == [mc.RESULT_DENIED, mc.RESULT_UNSUPPORTED]
    fc.send(mc.set_message_interval(1, mc.MSG_ID_ATTITUDE, 0.05))
    fc.send(mc.set_message_interval(1, mc.MSG_ID_NAV_CONTROLLER_OUTPUT, 0.05))
    got = fc.steps(12)
    assert of(got, "COMMAND_ACK")[0].result == mc.RESULT_ACCEPTED
    t = [m.time_boot_ms for m in of(got, "ATTITUDE")][2:]
    assert len(t) >= 9 and all(b - a == 50 for a, b in zip(t, t[1:], strict=False))


def test_guided_speed_and_altitude_checks(fc):
    fc.send(mc.change_speed(1, 100.0))
    fc.send(mc.change_speed(1, 10.0))
    fc.send(mc.change_speed(1, 26.0))
    fc.send(mc.change_altitude(1, 0.0))
    fc.send(mc.change_altitude(1, 305.0))
    got = fc.steps(2)
    assert [(a.command, a.result) for a in of(got, "COMMAND_ACK")] == [
        (43000, mc.RESULT_DENIED), (43000, mc.RESULT_DENIED), (43000, mc.RESULT_ACCEPTED),
        (43001, mc.RESULT_DENIED), (43001, mc.RESULT_ACCEPTED)]
    got = fc.steps(100)
    hud = of(got, "VFR_HUD")[-1]
    assert hud.airspeed == pytest.approx(26.0, abs=1.0)
    assert hud.alt == pytest.approx(305.0, abs=3.0)


def test_roll_override_mask_mode_and_3s_timeout(fc):
    roll = math.radians(20.0)

    def nav_roll(got):
        return [m.nav_roll for m in of(got, "NAV_CONTROLLER_OUTPUT")]

    # outside GUIDED: the setpoint is dropped and GUIDED_CHANGE_SPEED fails
    fc.send(mc.do_set_mode(1, mc.MODE_LOITER))
    fc.steps(1)
    fc.send(mc.set_attitude_target_roll(0.0, 1, roll))
    fc.send(mc.change_speed(1, 22.0))
    got = fc.steps(3)
    assert of(got, "COMMAND_ACK")[-1].result == mc.RESULT_FAILED
    assert all(abs(r - 20.0) > 0.5 for r in nav_roll(got))
    assert mc.decode_heartbeat(of(fc.steps(21), "HEARTBEAT")[-1]).custom_mode == mc.MODE_LOITER
    # SET_MODE message, acknowledged with command = 11
    fc.send(mc.set_mode(1, mc.MODE_GUIDED))
    got = fc.steps(2)  # the queue goes out at the end of the first step
    assert (of(got, "COMMAND_ACK")[-1].command, of(got, "COMMAND_ACK")[-1].result) == (11, mc.RESULT_ACCEPTED)
    # a mask that forces all axes is read as such (roll honoured; we count the rest as unsupported)
    fc.send(mc.set_attitude_target_roll(0.0, 1, roll))
    got = fc.steps(40)  # 2 s
    assert nav_roll(got) and all(r == pytest.approx(20.0, abs=1e-3) for r in nav_roll(got)[1:])
    assert math.degrees(of(got, "ATTITUDE")[-1].roll) == pytest.approx(20.0, abs=2.0)
    got = fc.steps(18)  # up to 2.9 s after the setpoint: still forced
    assert nav_roll(got)[-1] == pytest.approx(20.0, abs=1e-3)
    got = fc.steps(6)  # past 3 s: back to the loiter controller
    assert abs(nav_roll(got)[-1] - 20.0) > 0.5
    # a setpoint for another system is ignored
    fc.send(mc.set_attitude_target_roll(0.0, 7, roll))
    assert abs(nav_roll(fc.steps(3))[-1] - 20.0) > 0.5
    # one broadcast to system 0 is honoured, as ArduPilot's routing processes broadcasts locally
    fc.send(mc.set_attitude_target_roll(0.0, 0, roll))
    assert nav_roll(fc.steps(3))[-1] == pytest.approx(20.0, abs=1e-3)


def test_ground_station_reads_telemetry_with_pymavlink():
    from pymavlink import mavutil

    proc, ports = start_fc("--lockstep-timeout", "0.01")
    try:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports['follower']}", source_system=255,
                                          source_component=190)
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.wait_heartbeat(timeout=10)
        assert hb is not None and hb.get_srcSystem() == 1
        assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert conn.flightmode == "GUIDED"
        att = conn.recv_match(type="ATTITUDE", blocking=True, timeout=10)
        hud = conn.recv_match(type="VFR_HUD", blocking=True, timeout=10)
        assert att is not None and hud is not None and hud.airspeed > 15
        conn.close()
    finally:
        stop(proc)


def test_leader_flown_ahead_is_bit_for_bit_the_world_step():
    """In lockstep the FC flies the leader's next period while the bridge computes (its programme
    does not depend on the setpoints), then the follower on them: the world must be exactly what
    JSBSimWorld.step makes of the same setpoints, step after step."""
    import io

    import numpy as np

    from formation_bridge.sim.flight_controller import FcSim, FcSimConfig, Setpoints

    ahead, whole = (FcSim(FcSimConfig(seed=4, duration_s=5.0), out=io.StringIO()) for _ in range(2))
    try:
        for k in range(40):
            sp = Setpoints(0.3 * math.sin(0.2 * k), 22.0 + 0.1 * k, float(-ahead.world.x[2, 1, 0]) + 0.05 * k, True)
            ahead.sp = sp
            ahead._fly_leader_ahead()
            ahead._step_world()
            whole.world.step(np.array([sp.roll_rad]), np.array([sp.airspeed_mps]), np.array([sp.altitude_up_m]))
            for name in ("x", "theta_rad", "psi_rad", "_pos", "_vel_air", "t_s", "altitude_cmd_m", "failed"):
                assert np.array_equal(getattr(ahead.world, name), getattr(whole.world, name)), (k, name)
            for who in ("leader", "follower"):
                a, b = (getattr(w.world.twins[0], who).state() for w in (ahead, whole))
                assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True)), (k, who)
    finally:
        ahead.close()
        whole.close()


def test_flying_the_leaders_ahead_twice_is_refused():
    import io

    from formation_bridge.sim.flight_controller import FcSim, FcSimConfig

    fc = FcSim(FcSimConfig(seed=4, duration_s=5.0), out=io.StringIO())
    try:
        fc.world.fly_leaders_ahead()
        with pytest.raises(RuntimeError, match="flown ahead already"):
            fc.world.fly_leaders_ahead()  # a second flight of the same period would fly it twice
        fc._step_world()
        fc.world.fly_leaders_ahead()  # the next period, after the step
    finally:
        fc.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SO_TIMESTAMPNS (kernel receive stamps) is Linux's")
def test_a_datagram_is_stamped_when_it_arrives_not_when_it_is_read():
    """The setpoint latency uses the kernel's arrival stamp: work the FC does before reading its
    socket (the leader's look-ahead) is not counted as the bridge's."""
    import time

    from formation_bridge.sim.flight_controller import Endpoint

    ep = Endpoint("127.0.0.1", 0, mc.FOLLOWER_SYSID, mc.AUTOPILOT_COMPONENT)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert ep.stamped
        sent = time.time()
        tx.sendto(mc.pack(mc.heartbeat_companion(), mc.new_mav(1, 191)), ("127.0.0.1", ep.port))
        time.sleep(0.05)
        read = time.time()
        (msg,) = ep.receive()
        assert sent - 0.01 <= msg.rx_wall_s <= read - 0.045
    finally:
        tx.close()
        ep.sock.close()


def test_the_leader_broadcasts_its_airspeed_target_in_arduplanes_units():
    """speed_steps (24 m/s, then 28 m/s from 45 s): each leader step's NAV_CONTROLLER_OUTPUT (its
    autopilot, component 1) carries target minus the airspeed its VFR_HUD broadcasts, in cm/s, so
    the two add up to the programme's airspeed; the target steps at 45 s while the leader's airspeed
    has not yet moved."""
    proc, ports = start_fc("--scenario", "speed_steps", "--duration", "47")
    try:
        client = LockstepClient(ports)
        targets = []  # (t_s of the step, target, broadcast airspeed)
        for _ in range(925):
            got = client.step()
            hud, nco = of(got, "VFR_HUD", "leader"), of(got, "NAV_CONTROLLER_OUTPUT", "leader")
            att = of(got, "ATTITUDE", "leader")
            if hud:
                assert len(nco) == len(hud) == 1 and nco[0].get_srcComponent() == mc.AUTOPILOT_COMPONENT
                targets.append((att[0].time_boot_ms / 1000.0, hud[0].airspeed + mc.decode_aspd_error(nco[0]),
                                hud[0].airspeed))
    finally:
        stop(proc)
    assert len(targets) > 900
    before = [v for t, v, _ in targets if t < 44.99]
    after = [(t, v, a) for t, v, a in targets if t > 45.01]
    assert max(abs(v - 24.0) for v in before) < 1e-3 and max(abs(v - 28.0) for _, v, _ in after) < 1e-3
    first = next(t for t, v, _ in targets if abs(v - 28.0) < 1e-3)
    # the step the leader itself starts flying 28 m/s: its world's clock is a sum of 0.05 s steps
    world_t, k = 0.0, 0
    while world_t < 45.0:
        world_t, k = world_t + 0.05, k + 1
    assert first == pytest.approx(k * 0.05, abs=1e-9)
    assert abs(next(a for t, _, a in targets if t >= first) - 24.0) < 1.0  # the airspeed lags its new target
