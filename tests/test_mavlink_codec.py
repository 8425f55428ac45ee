"""Codec round trips: every message of our profile encoded, parsed back by real pymavlink, decoded."""

import math

import pytest

from formation_bridge.companion import codec as mc

TX = mc.new_mav(1, mc.ONBOARD_COMPUTER_COMPONENT)


def round_trip(msg, sysid=1, compid=mc.ONBOARD_COMPUTER_COMPONENT):
    tx = mc.new_mav(sysid, compid)
    buf = mc.pack(msg, tx)
    assert buf[0] == 0xFD  # MAVLink 2 magic
    rx = mc.new_mav(255, 190)
    out = mc.parse(rx, buf)
    assert len(out) == 1
    m = out[0]
    assert m.get_type() == msg.get_type()
    assert m.get_srcSystem() == sysid and m.get_srcComponent() == compid
    return m


def test_set_attitude_target_roll_only():
    m = round_trip(mc.set_attitude_target_roll(12.345, 1, math.radians(-27.0)))
    assert m.type_mask == 198 and m.target_system == 1 and m.target_component == 1
    assert m.time_boot_ms == 12345
    o = mc.decode_set_attitude_target(m)
    assert o.roll and not (o.pitch or o.yaw or o.throttle)
    assert o.roll_rad == pytest.approx(math.radians(-27.0), abs=1e-6)
    assert o.pitch_rad == pytest.approx(0.0, abs=1e-7) and o.yaw_rad == pytest.approx(0.0, abs=1e-7)


@pytest.mark.parametrize("mask, forced", [
    (198, (True, False, False, False)),
    (7, (True, True, True, True)),        # MAVSDK's set_attitude: everything, incl. throttle
    (71, (True, True, True, False)),
    (0, (True, True, True, True)),
    (255, (False, False, False, False)),
    (0b11000010, (True, False, True, False)),  # attitude ignored, pitch-rate ignored: roll + yaw
    (0b11000101, (False, True, False, False)),  # only the pitch bit left clear: pitch only
])
def test_arduplane_type_mask_semantics(mask, forced):
    msg = mc.mavlink.MAVLink_set_attitude_target_message(0, 1, 1, mask, mc.roll_quaternion(0.3), 0, 0, 0, 0.5)
    o = mc.decode_set_attitude_target(round_trip(msg))
    assert (o.roll, o.pitch, o.yaw, o.throttle) == forced


def test_change_speed_and_altitude_are_command_int():
    m = round_trip(mc.change_speed(1, 23.5))
    assert m.get_type() == "COMMAND_INT" and m.command == 43000
    assert (m.param1, m.param2, m.param3) == (0.0, 23.5, 0.0)
    m = round_trip(mc.change_altitude(1, 312.25, 1.5))
    assert m.command == 43001 and m.z == pytest.approx(312.25) and m.param3 == 1.5
    assert m.frame == mc.mavlink.MAV_FRAME_GLOBAL


def test_command_longs():
    m = round_trip(mc.set_message_interval(1, mc.MSG_ID_ATTITUDE, 0.05))
    assert m.command == mc.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and (m.param1, m.param2) == (30.0, 50000.0)
    assert round_trip(mc.set_message_interval(1, 74, -1)).param2 == -1.0
    m = round_trip(mc.do_set_mode(1, mc.MODE_GUIDED))
    assert m.command == mc.mavlink.MAV_CMD_DO_SET_MODE and (m.param1, m.param2) == (1.0, 15.0)
    m = round_trip(mc.arm(1, True))
    assert m.command == mc.mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1.0 and m.param2 == 0.0
    m = round_trip(mc.set_mode(1, mc.MODE_LOITER))
    assert (m.target_system, m.custom_mode, m.base_mode) == (1, 12, 1)


def test_heartbeats():
    hb = mc.decode_heartbeat(round_trip(mc.heartbeat_companion()))
    assert hb.mav_type == mc.mavlink.MAV_TYPE_ONBOARD_CONTROLLER and not hb.is_autopilot
    hb = mc.decode_heartbeat(round_trip(mc.heartbeat_autopilot(mc.MODE_GUIDED, True), 1, 1))
    assert hb.is_autopilot and hb.armed and hb.custom_mode == 15
    assert hb.mav_type == mc.mavlink.MAV_TYPE_FIXED_WING and hb.autopilot == mc.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert not mc.decode_heartbeat(round_trip(mc.heartbeat_autopilot(mc.MODE_LOITER, False), 1, 1)).armed


@pytest.mark.parametrize("az_deg, el_deg", [(0, 0), (35, -8), (-150, 20), (179, -45)])
def test_landing_target_body_frd(az_deg, el_deg):
    az, el = math.radians(az_deg), math.radians(el_deg)
    m = round_trip(mc.landing_target_body_frd(3.21, 42.0, az, el), 1, mc.SENSOR_COMPONENT)
    assert m.frame == mc.mavlink.MAV_FRAME_BODY_FRD and m.position_valid == 1 and m.time_usec == 3_210_000
    assert m.distance == pytest.approx(42.0) and m.angle_x == pytest.approx(az) and m.angle_y == pytest.approx(-el)
    fix = mc.decode_landing_target(m)
    assert fix.t_sample_s == 3.21
    assert fix.range_m == pytest.approx(42.0, rel=1e-6)
    assert fix.azimuth_rad == pytest.approx(az, abs=1e-6) and fix.elevation_rad == pytest.approx(el, abs=1e-6)
    # x forward, y right, z down
    assert m.x == pytest.approx(42 * math.cos(el) * math.cos(az), abs=1e-4)
    assert m.z == pytest.approx(-42 * math.sin(el), abs=1e-4)


def test_landing_target_without_position_is_refused():
    msg = mc.mavlink.MAVLink_landing_target_message(0, 0, mc.mavlink.MAV_FRAME_BODY_FRD, 0, 0, 10, 0, 0, 1, 0, 0,
                                                    (1, 0, 0, 0), 0, 0)
    assert mc.decode_landing_target(round_trip(msg)) is None


def test_telemetry_messages():
    m = round_trip(mc.attitude(1.5, 0.2, -0.05, 4.0, 0.01, 0.02, 0.03), 1, 1)
    a = mc.decode_attitude(m)
    assert a.t_s == 1.5 and a.roll_rad == pytest.approx(0.2) and a.yaw_rad == pytest.approx(4.0 - 2 * math.pi)
    assert (a.p_rad_s, a.q_rad_s, a.r_rad_s) == pytest.approx((0.01, 0.02, 0.03))
    m = round_trip(mc.vfr_hud(24.5, 25.0, math.radians(359.7), 0.55, 312.5, -0.4), 1, 1)
    v = mc.decode_vfr_hud(m)
    assert v.airspeed_mps == pytest.approx(24.5) and m.heading == 0 and m.throttle == 55
    assert v.altitude_amsl_m == pytest.approx(312.5) and v.climb_mps == pytest.approx(-0.4)
    m = round_trip(mc.sys_status(), 1, 1)
    assert m.voltage_battery == 16000 and not (m.onboard_control_sensors_present & mc.mavlink.MAV_SYS_STATUS_SENSOR_GPS)
    m = round_trip(mc.nav_controller_output(math.radians(30), 0.1, 1.0, 1.2, 120.0, -2.0, 0.5), 1, 1)
    # ArduPlane puts the airspeed error on the wire in cm/s (airspeed_error * 100), not the definition's m/s
    assert m.nav_roll == pytest.approx(30.0) and m.wp_dist == 120 and m.aspd_error == pytest.approx(50.0)
    assert mc.decode_aspd_error(m) == pytest.approx(0.5)
    m = round_trip(mc.command_ack(43000, mc.RESULT_DENIED, 1, 191), 1, 1)
    assert (m.command, m.result, m.target_system, m.target_component) == (43000, mc.RESULT_DENIED, 1, 191)
    m = round_trip(mc.timesync(0, 123_000_000_000))
    assert (m.tc1, m.ts1) == (0, 123_000_000_000)


@pytest.mark.parametrize("build", [
    lambda: mc.set_attitude_target_roll(1.0, 1, float("nan")),
    lambda: mc.set_attitude_target_roll(float("inf"), 1, 0.1),
    lambda: mc.change_speed(1, float("inf")),
    lambda: mc.change_altitude(1, float("nan")),
    lambda: mc.set_message_interval(1, 30, float("nan")),
    lambda: mc.landing_target_body_frd(1.0, float("nan"), 0, 0),
    lambda: mc.attitude(1.0, 0, float("nan"), 0),
    lambda: mc.vfr_hud(float("inf"), 0, 0, 0, 0, 0),
    lambda: mc.nav_controller_output(float("nan"), 0, 0, 0, 0, 0, 0),
])
def test_non_finite_is_never_encoded(build):
    with pytest.raises(mc.NonFiniteFieldError):
        build()


def test_tlog_readable_by_mavutil(tmp_path):
    import struct

    from pymavlink import mavutil

    path = tmp_path / "x.tlog"
    tx = mc.new_mav(1, 1)
    with open(path, "wb") as f:
        for i, msg in enumerate([mc.heartbeat_autopilot(15, True), mc.attitude(0.05, 0.1, 0, 0)]):
            f.write(struct.pack(">Q", 1_000_000 + i) + mc.pack(msg, tx))
    conn = mavutil.mavlink_connection(str(path))
    types = []
    while (m := conn.recv_msg()) is not None:
        types.append(m.get_type())
    assert types == ["HEARTBEAT", "ATTITUDE"]


def _parser_state(mav):
    return (mav.total_bytes_received, mav.total_packets_received, mav.total_receive_errors, mav.expected_length,
            mav.have_prefix_error, mav.buf_len(), mav.signing.goodsig_count, mav.signing.badsig_count,
            mav.signing.reject_count, dict(mav.signing.stream_timestamps))


def _datagrams(signed_key=None):
    """Datagrams a link may carry: whole frames (plain, signed, corrupted, truncated, two in one,
    MAVLink 1, garbage, a frame with trailing bytes), from two senders."""
    from formation_bridge.companion import signing

    tx_a, tx_b = mc.new_mav(1, 1), mc.new_mav(2, 1)
    if signed_key is not None:
        signing.enable(tx_a, signed_key, 0, initial_timestamp=1000)
    msgs = [mc.attitude(1.0, 0.1, -0.2, 0.3), mc.vfr_hud(24.0, 23.5, 0.4, 0.5, 310.0, -0.3),
            mc.heartbeat_autopilot(mc.MODE_GUIDED, True), mc.landing_target_body_frd(0.95, 30.0, 0.2, -0.1),
            mc.timesync(0, 5)]
    good = [mc.pack(m, tx) for m in msgs for tx in (tx_a, tx_b)]
    bad_crc = bytearray(good[0])
    bad_crc[-1 if signed_key is None else -14] ^= 0xFF
    bad_sig = bytearray(good[2])
    bad_sig[-1] ^= 0x55  # (a signature byte when signed, else the CRC)
    v1 = mc.mavlink.MAVLink(None, 3, 1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    frame_v1 = mc.attitude(2.0, 0.0, 0.0, 0.0).pack(v1, force_mavlink1=True)
    bad_flags = bytearray(good[4])
    bad_flags[2] |= 0x04
    return [*good, bytes(bad_crc), bytes(bad_sig), good[0][:-3], good[1] + good[3], frame_v1, b"\x00\x01\x02",
            good[5] + b"\x00", bytes(bad_flags), good[6], good[6]]  # (the repeat: a replay when signed)


@pytest.mark.parametrize("dialect", ["ardupilotmega", "all"])  # (mavutil links may parse with "all")
@pytest.mark.parametrize("signed", [False, True])
def test_one_frame_fast_path_equals_pymavlink_parser(signed, dialect):
    """parse_datagram's direct decode of a one-frame datagram gives what pymavlink's byte parser
    gives: the same messages (or BAD_DATA, with its reason), counters, signing state and parser state."""
    import importlib

    from formation_bridge.companion import signing

    key = signing.SigningKey(bytes(range(1, 33))) if signed else None
    module = importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    fast, slow = module.MAVLink(None, 9, 1), module.MAVLink(None, 9, 1)
    fast.robust_parsing = slow.robust_parsing = True
    if key is not None:
        for mav in (fast, slow):
            signing.enable(mav, key, 0, initial_timestamp=1000)
    for data in _datagrams(key):
        got = mc.parse_datagram(fast, data)
        want = module.MAVLink.parse_buffer(slow, data) or []
        mc.drop_partial(slow)
        assert [(m.get_type(), bytes(m.get_msgbuf()), getattr(m, "reason", None)) for m in got] == \
               [(m.get_type(), bytes(m.get_msgbuf()), getattr(m, "reason", None)) for m in want], data
        assert [m.to_dict() for m in got if m.get_type() != "BAD_DATA"] == \
               [m.to_dict() for m in want if m.get_type() != "BAD_DATA"]
        assert _parser_state(fast) == _parser_state(slow), data

