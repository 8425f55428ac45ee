"""The codec's fast paths (issue #6: sim speed) give pymavlink's bytes and messages exactly.

``mavlink_codec.pack`` frames unsigned MAVLink 2 messages itself and ``parse_datagram`` decodes
an unsigned one-frame datagram through a precomputed layout; both must be indistinguishable from
pymavlink 2.4's own ``msg.pack(mav)`` and ``MAVLink.decode``."""

from __future__ import annotations

import importlib
import math
import random

import pytest

from formation_bridge.companion import codec as mc
from formation_bridge.companion import signing


def _messages(rng: random.Random) -> list:
    """One of each message the simulated FC and the bridge put on the wire, with random fields."""
    u = rng.uniform
    return [
        mc.attitude(u(0, 4e6), u(-3, 3), u(-1.5, 1.5), u(-3, 3), u(-2, 2), u(-2, 2), u(-2, 2)),
        mc.attitude(0.0, 0.0, 0.0, 0.0),  # all zeros: the payload trimmed to one byte
        mc.vfr_hud(u(0, 40), u(0, 40), u(0, 2 * math.pi), u(0, 1), u(-100, 3000), u(-10, 10)),
        mc.nav_controller_output(u(-1, 1), u(-0.5, 0.5), u(0, 6.3), u(-3.1, 3.1), u(0, 5e4), u(-50, 50), u(-5, 5)),
        mc.landing_target_body_frd(u(0, 4e3), u(1, 300), u(-3.1, 3.1), u(-1.5, 1.5)),
        mc.timesync(0, rng.randrange(1, 2**62)), mc.timesync(rng.randrange(1, 2**62), rng.randrange(1, 2**62)),
        mc.heartbeat_autopilot(rng.choice([mc.MODE_GUIDED, mc.MODE_LOITER, mc.MODE_AUTO]), rng.random() < 0.5),
        mc.heartbeat_companion(), mc.sys_status(),
        mc.set_attitude_target_roll(u(0, 4e3), 1, u(-0.8, 0.8)),
        mc.change_speed(1, round(u(15, 30), 2)), mc.change_altitude(1, round(u(50, 500), 1)),
        mc.set_message_interval(1, mc.MSG_ID_ATTITUDE, 0.05),
        mc.command_ack(rng.choice([43000, 511, 176]), rng.choice([0, 2, 4]), 1, 191),
    ]


def test_pack_gives_pymavlink_bytes_and_sequence():
    rng = random.Random(6)
    fast, ref = mc.new_mav(1, 1), mc.new_mav(1, 1)
    for _ in range(300):
        for msg in _messages(rng):
            want = msg.pack(ref)
            ref.seq = (ref.seq + 1) % 256
            assert mc.pack(msg, fast) == want, msg.get_type()
            assert fast.seq == ref.seq


def test_pack_on_a_signing_link_is_pymavlink_s():
    key = signing.SigningKey(bytes(range(1, 33)))
    fast, ref = mc.new_mav(1, 1), mc.new_mav(1, 1)
    for mav in (fast, ref):
        signing.enable(mav, key, 0, initial_timestamp=1000)
    for msg in _messages(random.Random(1)):
        want = msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert mc.pack(msg, fast) == want


@pytest.mark.parametrize("dialect", ["ardupilotmega", "all"])
def test_unsigned_decode_equals_pymavlink_decode(dialect):
    """Every field, the frame attributes and the parser counters, for random messages of every
    type on the hot path (the datagram fast path of parse_datagram)."""
    module = importlib.import_module(f"pymavlink.dialects.v20.{dialect}")
    rng = random.Random(3)
    tx = mc.new_mav(2, 1)
    fast, slow = module.MAVLink(None, 9, 1), module.MAVLink(None, 9, 1)
    fast.robust_parsing = slow.robust_parsing = True
    for _ in range(200):
        for msg in _messages(rng):
            data = mc.pack(msg, tx)
            (got,) = mc.parse_datagram(fast, data)
            want = slow.decode(bytearray(data))
            assert type(got) is type(want)
            assert got.to_dict() == want.to_dict()
            for attr in ("_msgbuf", "_payload", "_crc", "_signed", "_link_id", "_type", "_fieldnames",
                         "_instances", "_instance_field"):
                assert getattr(got, attr) == getattr(want, attr), attr
            assert vars(got._header) == vars(want._header)
            assert [getattr(got, f) for f in got.get_fieldnames()] == [getattr(want, f) for f in want.get_fieldnames()]


def test_a_corrupt_frame_is_still_bad_data_with_pymavlink_s_reason():
    tx, rx = mc.new_mav(1, 1), mc.new_mav(9, 1)
    frame = bytearray(mc.pack(mc.attitude(1.0, 0.1, 0.2, 0.3), tx))
    frame[12] ^= 0x40  # a payload byte: the CRC no longer matches
    (m,) = mc.parse_datagram(rx, bytes(frame))
    assert m.get_type() == "BAD_DATA" and "invalid MAVLink CRC" in m.reason
    assert rx.total_receive_errors == 1


def test_a_tlog_write_after_close_fails_and_never_reaches_another_file(tmp_path):
    """The writer keeps its descriptor number for speed; after close() a late write must fail,
    not land in whatever file the OS gave that number to next (review finding)."""
    import os

    from formation_bridge.companion.bridge import TlogWriter

    log = TlogWriter(tmp_path / "a.tlog")
    log.write(b"\xfd\x01frame")
    log.close()
    other = open(tmp_path / "other.txt", "wb", buffering=0)  # noqa: SIM115 (likely reuses the number)
    try:
        with pytest.raises(OSError):
            log.write(b"\xfd\x01late")
    finally:
        other.close()
    assert os.path.getsize(tmp_path / "other.txt") == 0
    assert os.path.getsize(tmp_path / "a.tlog") == 8 + len(b"\xfd\x01frame")
