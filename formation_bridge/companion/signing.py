"""MAVLink 2 message signing: the key file, link set-up, and a signature check that verifies first.

A signed MAVLink 2 frame ends with a 13-byte block: ``link_id`` (1 byte), ``timestamp`` (6 bytes,
little-endian, 10 µs units since 2015-01-01T00:00:00Z) and the first 6 bytes of
``sha256(key + frame up to and including the timestamp)``. A receiver keeps the last timestamp
of every stream ``(link_id, src_system, src_component)`` and refuses a timestamp that does not
increase (replay protection); a stream it has not seen yet is accepted if its timestamp is at
most 60 s behind the receiver's own.

**Check order.** The C library (``mavlink_helpers.h`` ``mavlink_signature_check``) compares the
signature first and only then looks at, and stores, the timestamp. pymavlink 2.4.50's generated
``MAVLink.check_signature`` stores the packet's timestamp *before* comparing the signature, so a
single forged frame (any key, valid CRC, the victim stream's ids) with a far-future timestamp
makes every later genuine frame of that stream "old" and rejected: a lock-out. :func:`enable`
replaces the check on the parser instance with :func:`check_signature`, which mirrors the C
order: nothing about an unverified frame changes the receiver's state.

**What is accepted unsigned** when signing is on: only RADIO_STATUS and RADIO, as ArduPilot
does (``libraries/GCS_MAVLink/GCS_Signing.cpp`` ``accept_unsigned_callback``; ArduPilot also
accepts everything on its USB channel 0, which we do not model). A wrongly signed frame gets
the same treatment as an unsigned one (pymavlink and the C library both consult the callback).

**Key file**: exactly 32 raw bytes, or 64 hexadecimal characters (surrounding whitespace,
e.g. a trailing newline, ignored). The file must not be accessible by group or others (mode
0600 or stricter), must be a regular file, and the key must not be all zero (all zero means
"signing off" to ArduPilot). Errors name the file, never its contents; nothing here logs,
prints or formats the key (:class:`SigningKey` hides it in ``repr``).
"""

from __future__ import annotations

import functools
import hashlib
import hmac
import os
import stat
import struct
import time
from pathlib import Path

from formation_bridge.errors import InputError

KEY_BYTES = 32
SIGNING_EPOCH_UNIX_S = 1420070400
"""2015-01-01T00:00:00Z: the origin of MAVLink signing timestamps."""
TIMESTAMP_UNITS_PER_S = 100_000
"""Signing timestamps count 10 µs."""
NEW_STREAM_WINDOW = 60 * TIMESTAMP_UNITS_PER_S
"""A new stream is accepted if its timestamp is at most 60 s behind ours (pymavlink and C library)."""
MSG_ID_RADIO_STATUS = 109
MSG_ID_RADIO = 166
ACCEPT_UNSIGNED = frozenset({MSG_ID_RADIO_STATUS, MSG_ID_RADIO})
"""Message ids accepted without a valid signature (ArduPilot's accept_list)."""
_MAX_KEY_FILE_BYTES = 256


class SigningKey:
    """A 32-byte MAVLink signing key that never shows itself in ``repr``/``str``."""

    __slots__ = ("_secret", "source")

    def __init__(self, secret: bytes, source: str = "") -> None:
        if len(secret) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes")
        self._secret = bytes(secret)
        self.source = source

    @property
    def secret(self) -> bytes:
        return self._secret

    def __repr__(self) -> str:
        return f"SigningKey(<{KEY_BYTES} bytes from {self.source or 'memory'}>)"

    __str__ = __repr__


def load_key(path: str | os.PathLike, flag: str = "--signing-key") -> SigningKey:
    """Read and check a key file (see the module docstring). Any problem: InputError naming the file."""
    where = f"{flag} {path}"
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as err:
        raise InputError(f"cannot read the key file ({err.strerror})", source=where) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError("not a regular file", source=where)
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise InputError(f"permissions {mode:04o} are too open: a signing key must not be accessible by group "
                         f"or others (chmod 600 {path})", source=where)
    try:
        with open(p, "rb") as f:
            data = f.read(_MAX_KEY_FILE_BYTES + 1)
    except OSError as err:
        raise InputError(f"cannot read the key file ({err.strerror})", source=where) from None
    if len(data) == KEY_BYTES:
        secret = data
    else:
        text = data.strip()
        try:
            secret = bytes.fromhex(text.decode("ascii")) if len(text) == 2 * KEY_BYTES else b""
        except (UnicodeDecodeError, ValueError):
            secret = b""
        if len(secret) != KEY_BYTES:
            raise InputError(f"must hold exactly {KEY_BYTES} raw bytes or {2 * KEY_BYTES} hexadecimal characters "
                             f"(it holds {len(data) if len(data) <= _MAX_KEY_FILE_BYTES else 'more than 256'} bytes "
                             "that are neither)", source=where)
    if not any(secret):
        raise InputError("the key is all zero, which means 'signing off' in MAVLink", source=where)
    return SigningKey(secret, source=str(path))


def timestamp_now(unix_s: float | None = None) -> int:
    """The signing timestamp (10 µs units since 2015-01-01) of a wall-clock time (default: now)."""
    t = time.time() if unix_s is None else unix_s
    return int(max(t - SIGNING_EPOCH_UNIX_S, 0.0) * TIMESTAMP_UNITS_PER_S)


def frame_timestamp(msgbuf: bytes | bytearray) -> tuple[int, int]:
    """(link_id, timestamp) of a signed frame."""
    tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
    return msgbuf[-13], tlow + (thigh << 32)


def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Verify the signature of ``msgbuf`` with ``mav.signing.secret_key`` first; only a genuine
    frame is then held to the stream's timestamp rules and may advance the stored timestamps.

    Drop-in for pymavlink's ``MAVLink.check_signature`` (same arguments and result)."""
    signing = mav.signing
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False
    link_id, timestamp = frame_timestamp(msgbuf)
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False  # replayed or reordered
    elif timestamp + NEW_STREAM_WINDOW < signing.timestamp:
        return False  # a "new" stream from more than a minute ago
    signing.stream_timestamps[stream] = timestamp
    # we send on from the newest genuine timestamp seen (both libraries do this)
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def _accept_unsigned(mav, msg_id: int) -> bool:
    return msg_id in ACCEPT_UNSIGNED


def enable(mav, key: SigningKey, link_id: int = 0, initial_timestamp: int | None = None) -> None:
    """Sign everything ``mav`` (a pymavlink ``MAVLink``) sends and require valid signatures on
    what it parses (RADIO_STATUS / RADIO excepted), with the verify-first :func:`check_signature`.

    A rejected frame comes out of a robust parser as BAD_DATA ("Invalid signature") and is
    counted in ``mav.signing.reject_count``."""
    s = mav.signing
    s.secret_key = key.secret
    s.sign_outgoing = True
    s.link_id = int(link_id) & 0xFF
    s.timestamp = timestamp_now() if initial_timestamp is None else int(initial_timestamp)
    s.allow_unsigned_callback = _accept_unsigned
    mav.check_signature = functools.partial(check_signature, mav)


def stats(mav) -> dict[str, int]:
    """Counters of ``mav``'s signing state: signed frames seen, good and bad signatures, frames
    accepted unsigned (RADIO_STATUS) and rejected."""
    s = mav.signing
    return {"signed_seen": s.sig_count, "good": s.goodsig_count, "bad": s.badsig_count,
            "unsigned_accepted": s.unsigned_count, "rejected": s.reject_count}


__all__ = ["ACCEPT_UNSIGNED", "KEY_BYTES", "SigningKey", "check_signature", "enable", "frame_timestamp", "load_key",
           "stats", "timestamp_now"]
