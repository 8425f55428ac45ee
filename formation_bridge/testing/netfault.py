"""A bad link on purpose: a loopback UDP proxy that drops, delays, duplicates and reorders
datagrams, and a seeded mutator that corrupts real MAVLink frames. Test equipment only:
nothing in the flight path imports this module.

:class:`FaultyLink` sits between a client that connects out (the bridge's ``udpout:`` links)
and servers that answer every peer (fc_sim's endpoints, ArduPilot's ``udpin`` ports)::

    bridge --udpout--> [front port | FaultyLink | back socket] --> fc_sim port
           <--------------------------------------------------

Each named link gets a front port the client connects to; what arrives there goes out of the
back socket to the server ("up": the bridge's commands), what the server answers goes back
to the client's last address ("down": telemetry). Every datagram meets the direction's
:class:`LinkFaults`, drawn from one seeded generator. The faults can be changed while it runs
(:meth:`FaultyLink.set_faults`: a blackout is ``LinkFaults(drop=1.0)``), a ``tap`` sees every
datagram as it arrives (before the faults), and :meth:`FaultyLink.inject` puts extra datagrams
on a link from the legitimate peer's address (how ``scripts/fuzz_mavlink.py`` fuzzes both
ends). Delays are wall-clock: run the simulated FC with ``--realtime`` for them to mean
anything (in lockstep the FC waits for the bridge whatever the latency).

:class:`FrameMutator` turns a corpus of real frames into fuzz: bit flips, overwritten bytes,
bad length bytes, bad CRCs, truncations, extensions, concatenations, split frames, other
message ids and system ids with the CRC made valid again, NaN/inf/extreme field values with
a valid CRC, MAVLink 1 and signed-flag frames, and plain random bytes. The frame layout it
edits (MAVLink 2: magic 0xFD, len, incompat, compat, seq, sysid, compid, msgid[3], payload,
crc[2], signature[13]) is the one in pymavlink's generated ``MAVLink.decode``.
"""

from __future__ import annotations

import heapq
import math
import re
import select
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from formation_bridge.companion import codec as mc

# -- shared set-up of the fault and fuzz flights (scripts/bench_link_faults.py, scripts/fuzz_mavlink.py,
#    tests/test_fly.py) ------------------------------------------------------------------------------------

NEAR_SCENARIO = """\
name: near_circle
duration_s: {duration}
control_hz: 20
leader:
  start: {{altitude_m: 300, airspeed_mps: 24, course_deg: 0}}
  program:
    - {{duration_s: {duration}, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}}
formation: {{range_m: 30, eta_l_deg: 225, xi_f_deg: 0}}
follower_start: {{range_m: 36, eta_l_deg: 215, xi_f_deg: 0, airspeed_mps: 24, course_offset_deg: 0}}
sensor: paper
wind: {{north_mps: 0, east_mps: 0, down_mps: 0}}
settle_by_s: {duration}
steady_window_s: 10
"""
"""circle_paper's leader and set-point with the follower starting 6 m off it (settles in ~10 s)."""
TEST_KEY_HEX = "5c" * 16 + "a3" * 16
"""A fixed signing key for test flights (never a real one)."""


def write_near_scenario(path, duration_s: float):
    """Write :data:`NEAR_SCENARIO` lasting ``duration_s`` (rounded up to whole seconds) to ``path``."""
    from pathlib import Path

    path = Path(path)
    path.write_text(NEAR_SCENARIO.format(duration=int(math.ceil(duration_s))))
    return path

UP, DOWN = "up", "down"
"""Directions: client (bridge) -> server (FC), and back."""

# -- link faults -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinkFaults:
    """What happens to each datagram in one direction (probabilities per datagram, delays in wall s)."""

    drop: float = 0.0
    """Probability a datagram is lost."""
    delay_s: float = 0.0
    """Fixed one-way latency."""
    jitter_s: float = 0.0
    """Extra latency, uniform in [0, jitter_s]: datagrams closer together than the jitter overtake each other."""
    duplicate: float = 0.0
    """Probability a datagram arrives twice (the copy with its own latency draw)."""
    reorder: float = 0.0
    """Probability a datagram is held back by ``reorder_s`` more, so that later ones overtake it."""
    reorder_s: float = 0.06

    def __post_init__(self) -> None:
        for name in ("drop", "duplicate", "reorder"):
            p = getattr(self, name)
            if not (math.isfinite(p) and 0.0 <= p <= 1.0):
                raise ValueError(f"LinkFaults.{name} must be a probability in [0, 1] (got {p!r})")
        for name in ("delay_s", "jitter_s", "reorder_s"):
            s = getattr(self, name)
            if not (math.isfinite(s) and s >= 0.0):
                raise ValueError(f"LinkFaults.{name} must be >= 0 seconds (got {s!r})")

    @property
    def clean(self) -> bool:
        return self == LinkFaults()


BLACKOUT = LinkFaults(drop=1.0)


@dataclass
class _Pair:
    name: str
    server: tuple[str, int]
    front: socket.socket
    back: socket.socket
    client: tuple[str, int] | None = None


@dataclass
class LinkStats:
    """Datagram counts per direction: arrived, dropped, delivered (copies included), duplicated, held back, injected."""

    arrived: Counter = field(default_factory=Counter)
    dropped: Counter = field(default_factory=Counter)
    delivered: Counter = field(default_factory=Counter)
    duplicated: Counter = field(default_factory=Counter)
    reordered: Counter = field(default_factory=Counter)
    injected: Counter = field(default_factory=Counter)

    def as_dict(self) -> dict[str, dict[str, int]]:
        return {k: dict(getattr(self, k)) for k in ("arrived", "dropped", "delivered", "duplicated", "reordered",
                                                    "injected")}


class FaultyLink:
    """The proxy (see the module docstring). ``servers``: link name -> the server's UDP port on ``host``.

    Use as a context manager (or :meth:`start` / :meth:`close`); :attr:`ports` are the front
    ports to give the client (``udpout:127.0.0.1:PORT``)."""

    def __init__(self, servers: dict[str, int], up: LinkFaults = LinkFaults(), down: LinkFaults = LinkFaults(),
                 seed: int = 0, host: str = "127.0.0.1",
                 tap: Callable[[str, str, bytes], None] | None = None) -> None:
        self.host = host
        self.faults = {UP: up, DOWN: down}
        self.rng = np.random.default_rng(seed)
        self.tap = tap
        self.stats = LinkStats()
        self.pairs: dict[str, _Pair] = {}
        for name, port in servers.items():
            front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            front.bind((host, 0))
            back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            back.bind((host, 0))
            for s in (front, back):
                s.setblocking(False)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
            self.pairs[name] = _Pair(name, (host, port), front, back)
        self._queue: list[tuple[float, int, str, str, bytes]] = []
        """Heap of (due wall time, sequence, link, direction, datagram)."""
        self._seq = 0
        self._lock = threading.Lock()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._stop = False
        self._thread: threading.Thread | None = None

    @property
    def ports(self) -> dict[str, int]:
        return {name: p.front.getsockname()[1] for name, p in self.pairs.items()}

    def set_faults(self, up: LinkFaults | None = None, down: LinkFaults | None = None) -> None:
        """Change the faults from now on (datagrams already in flight keep their fate)."""
        with self._lock:
            if up is not None:
                self.faults[UP] = up
            if down is not None:
                self.faults[DOWN] = down

    def inject(self, name: str, direction: str, data: bytes) -> bool:
        """Send ``data`` on link ``name`` now, past the faults, from the legitimate peer's address:
        ``UP`` to the server from the back socket, ``DOWN`` to the client from the front port
        (False if no client has been heard on that link yet)."""
        if not self._send(name, direction, data):
            return False
        self.stats.injected[direction] += 1
        return True

    # -- the loop ---------------------------------------------------------------------------------------

    def start(self) -> FaultyLink:
        self._thread = threading.Thread(target=self._run, name="FaultyLink", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop = True
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._thread is not None:
            self._thread.join(5)
        for p in self.pairs.values():
            p.front.close()
            p.back.close()
        self._wake_r.close()
        self._wake_w.close()

    def __enter__(self) -> FaultyLink:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _schedule(self, name: str, direction: str, data: bytes) -> None:
        """One arriving datagram: its fate under the direction's faults."""
        with self._lock:
            f = self.faults[direction]
        self.stats.arrived[direction] += 1
        rng = self.rng
        if f.drop and rng.random() < f.drop:
            self.stats.dropped[direction] += 1
            return
        copies = 2 if f.duplicate and rng.random() < f.duplicate else 1
        if copies == 2:
            self.stats.duplicated[direction] += 1
        now = time.monotonic()
        for _ in range(copies):
            latency = f.delay_s + (rng.random() * f.jitter_s if f.jitter_s else 0.0)
            if f.reorder and rng.random() < f.reorder:
                latency += f.reorder_s
                self.stats.reordered[direction] += 1
            if latency <= 0.0:
                self._deliver(name, direction, data)
            else:
                self._seq += 1
                heapq.heappush(self._queue, (now + latency, self._seq, name, direction, data))

    def _send(self, name: str, direction: str, data: bytes) -> bool:
        """``UP`` to the server from the back socket, ``DOWN`` to the client from the front port;
        False if there is no client yet or the send failed (a full buffer, a server that left:
        the datagram is lost, as on a link)."""
        pair = self.pairs[name]
        try:
            if direction == UP:
                pair.back.sendto(data, pair.server)
            elif pair.client is not None:
                pair.front.sendto(data, pair.client)
            else:
                return False
        except OSError:
            return False
        return True

    def _deliver(self, name: str, direction: str, data: bytes) -> None:
        if self._send(name, direction, data):
            self.stats.delivered[direction] += 1

    def _run(self) -> None:
        readers = {self._wake_r: None}
        for p in self.pairs.values():
            readers[p.front] = (p, UP)
            readers[p.back] = (p, DOWN)
        while not self._stop:
            timeout = 0.2
            if self._queue:
                timeout = max(0.0, min(timeout, self._queue[0][0] - time.monotonic()))
            ready, _, _ = select.select(list(readers), [], [], timeout)
            for sock in ready:
                if sock is self._wake_r:
                    try:
                        sock.recv(64)
                    except OSError:
                        pass
                    continue
                pair, direction = readers[sock]
                for _ in range(256):  # bounded: the other sockets and the delivery queue get their turn
                    try:
                        data, addr = sock.recvfrom(65535)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:  # ICMP port unreachable: a peer went away
                        continue
                    if direction == UP:
                        pair.client = addr  # the client's last address (a restarted bridge gets a new port)
                    elif addr != pair.server:
                        continue  # the back socket speaks only with its server
                    if self.tap is not None:
                        self.tap(pair.name, direction, data)
                    self._schedule(pair.name, direction, data)
            now = time.monotonic()
            while self._queue and self._queue[0][0] <= now:
                _, _, name, direction, data = heapq.heappop(self._queue)
                self._deliver(name, direction, data)


# -- frames ------------------------------------------------------------------------------------------------

MAGIC_V2, MAGIC_V1 = 0xFD, 0xFE
HEADER_V2, HEADER_V1 = 10, 6
SIGNATURE_LEN = 13
_SIZES = {"b": 1, "B": 1, "c": 1, "?": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4, "q": 8, "Q": 8, "d": 8, "s": 1}


def frame_msgid(frame: bytes) -> int | None:
    if len(frame) >= HEADER_V2 and frame[0] == MAGIC_V2:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= HEADER_V1 and frame[0] == MAGIC_V1:
        return frame[5]
    return None


def with_crc(frame: bytes | bytearray) -> bytes:
    """``frame`` (one whole MAVLink 1 or 2 frame) with its CRC recomputed for its length byte and
    message id (pymavlink's x25 + crc_extra); a signature block, if flagged, is kept as it is (so
    it no longer verifies). Unknown message ids get no valid CRC (there is no crc_extra)."""
    b = bytearray(frame)
    end = _crc_offset(b)
    if end is None:
        return bytes(b)
    crc = mc.mavlink.x25crc(bytes(b[1:end]) + bytes([mc.mavlink.mavlink_map[frame_msgid(b)].crc_extra])).crc
    b[end:end + 2] = struct.pack("<H", crc)
    return bytes(b)


def _crc_offset(frame: bytes | bytearray) -> int | None:
    """Where the CRC of ``frame`` is, if it is a whole frame of a known message id (else None)."""
    msgid = frame_msgid(frame)
    if msgid is None or msgid not in mc.mavlink.mavlink_map:
        return None
    end = (HEADER_V2 if frame[0] == MAGIC_V2 else HEADER_V1) + frame[1]
    return end if len(frame) >= end + 2 else None


def split_frames(data: bytes) -> list[bytes]:
    """Whole frames of a datagram made of whole frames (as our senders make them)."""
    out, i = [], 0
    while i + 3 <= len(data):
        if data[i] == MAGIC_V2:
            size = HEADER_V2 + data[i + 1] + 2 + (SIGNATURE_LEN if data[i + 2] & 1 else 0)
        elif data[i] == MAGIC_V1:
            size = HEADER_V1 + data[i + 1] + 2
        else:
            break
        out.append(bytes(data[i:i + size]))
        i += size
    return out


def wire_fields(msgid: int) -> list[tuple[str, int, str]]:
    """(field name, payload byte offset, struct code) of each scalar on the wire, arrays expanded
    (name[k]), in wire order (pymavlink's sorted ``unpacker``)."""
    msgtype = mc.mavlink.mavlink_map[msgid]
    codes = [(int(n) if n else 1, c) for n, c in re.findall(r"(\d*)([a-zA-Z?])", msgtype.unpacker.format)]
    # wire order -> field names: orders[i] is the wire position of field i
    wire_names = [""] * len(codes)
    for i, name in enumerate(msgtype.fieldnames):
        wire_names[msgtype.orders[i]] = name
    out, offset = [], 0
    for (count, code), name in zip(codes, wire_names, strict=True):
        if code == "s":
            out.append((name, offset, f"{count}s"))
            offset += count
            continue
        for k in range(count):
            out.append((f"{name}[{k}]" if count > 1 else name, offset, code))
            offset += _SIZES[code]
    return out


FLOAT_SPECIALS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4028235e38, -3.4028235e38, 1e30, -1e30, 1.4e-45,
                  1e6, -1e6, 65535.0, -1.0)
"""Field values that break arithmetic: NaN, infinities, float32 extremes, denormals, large and negative."""
_INT_RANGES = {"b": (-128, 127), "B": (0, 255), "h": (-32768, 32767), "H": (0, 65535), "i": (-2**31, 2**31 - 1),
               "I": (0, 2**32 - 1), "q": (-2**63, 2**63 - 1), "Q": (0, 2**64 - 1), "c": (0, 255), "?": (0, 1)}


class FrameMutator:
    """Seeded fuzz from a corpus of real frames: :meth:`next` -> (kind, datagram bytes).

    ``kinds`` weights which mutations are drawn (default: all of :data:`KINDS` equally).
    ``keep_identity`` False maps every valid-CRC mutant onto a foreign system id (so that it
    tests the receivers' filters rather than spoofing the legitimate peer). :attr:`counts`
    counts the datagrams made per kind."""

    KINDS = ("bitflip", "bytes", "length", "crc", "truncate", "extend", "msgid", "ids", "field", "field_nonfinite",
             "concat", "split", "signed_flag", "incompat", "v1", "random", "random_magic", "replay")
    VALID_CRC = frozenset({"truncate", "extend", "msgid", "ids", "field", "field_nonfinite", "v1", "replay"})
    """Kinds whose frames carry a valid CRC (they reach the application unless filtered)."""

    def __init__(self, corpus: Sequence[bytes], seed: int = 0, kinds: dict[str, float] | None = None,
                 keep_identity: bool = True) -> None:
        frames = [f for data in corpus for f in split_frames(data)]
        frames = [f for f in frames if frame_msgid(f) in mc.mavlink.mavlink_map and f[0] == MAGIC_V2]
        if not frames:
            raise ValueError("FrameMutator needs a corpus with at least one known MAVLink 2 frame")
        self.corpus = frames
        self.rng = np.random.default_rng(seed)
        weights = kinds or dict.fromkeys(self.KINDS, 1.0)
        unknown = set(weights) - set(self.KINDS)
        if unknown:
            raise ValueError(f"unknown mutation kinds {sorted(unknown)}; known: {', '.join(self.KINDS)}")
        self.kinds = tuple(weights)
        p = np.array([weights[k] for k in self.kinds], dtype=float)
        self.p = p / p.sum()
        self.keep_identity = keep_identity
        self.counts: Counter = Counter()
        self._known_ids = np.array(sorted(mc.mavlink.mavlink_map))
        self._fields: dict[int, list] = {}
        self._pending_tail: bytes | None = None
        self._drawn: list[str] = []

    # -- helpers --------------------------------------------------------------------------------------

    def _pick(self) -> bytes:
        return self.corpus[int(self.rng.integers(len(self.corpus)))]

    def _foreign(self, frame: bytearray) -> bytearray:
        """With ``keep_identity`` False: a foreign source system and, if the message has one, a
        foreign target system (never the follower 1, the leader 2, broadcast 0 or a GCS 255). A
        MAVLink 2 payload cut before its target system (the receiver zero-fills it: broadcast, which
        ArduPilot acts on) is first zero-extended up to it, so that the frame names its foreign target."""
        if self.keep_identity or frame[0] not in (MAGIC_V1, MAGIC_V2):
            return frame
        header = HEADER_V2 if frame[0] == MAGIC_V2 else HEADER_V1
        frame[5 if header == HEADER_V2 else 3] = int(self.rng.integers(3, 255))  # the source system
        msgid = frame_msgid(frame)
        if msgid in mc.mavlink.mavlink_map:
            for name, offset, _ in self._fields_of(msgid):
                if name != "target_system":
                    continue
                n = frame[1]
                if offset >= n and header == HEADER_V2 and len(frame) >= header + n:
                    frame[header + n:header + n] = bytes(offset + 1 - n)
                    frame[1] = offset + 1
                if offset < frame[1] and header + offset < len(frame):  # (a length byte may claim more)
                    frame[header + offset] = int(self.rng.integers(3, 255))
        return frame

    def _payload_view(self, frame: bytes) -> tuple[bytearray, int, int]:
        """(frame with its payload zero-padded to the message's full size, msgid, payload size)."""
        msgid = frame_msgid(frame)
        size = mc.mavlink.mavlink_map[msgid].unpacker.size
        n = frame[1]
        signed = frame[2] & 1
        body = bytearray(frame[:HEADER_V2 + n]) + bytes(max(0, size - n))
        body[1] = max(n, size)
        tail = frame[HEADER_V2 + n:]  # crc (+ signature)
        return body + bytearray(tail[:2]) + (bytearray(tail[2:]) if signed else bytearray()), msgid, max(n, size)

    def _fields_of(self, msgid: int) -> list:
        if msgid not in self._fields:
            self._fields[msgid] = wire_fields(msgid)
        return self._fields[msgid]

    def _set_field(self, frame: bytes, nonfinite: bool) -> bytes:
        b, msgid, _ = self._payload_view(frame)
        fields = [f for f in self._fields_of(msgid) if not f[2].endswith("s")]
        if nonfinite:
            fields = [f for f in fields if f[2] in "fd"] or fields
        n_changes = 1 + int(self.rng.integers(3))
        for _ in range(n_changes):
            _, offset, code = fields[int(self.rng.integers(len(fields)))]
            at = HEADER_V2 + offset
            if code in "fd":
                specials = FLOAT_SPECIALS[:3] if nonfinite else FLOAT_SPECIALS
                value = specials[int(self.rng.integers(len(specials)))]
                b[at:at + _SIZES[code]] = struct.pack("<" + code, value)
            else:
                lo, hi = _INT_RANGES[code]
                pick = int(self.rng.integers(6))
                if pick == 5:  # any bit pattern
                    b[at:at + _SIZES[code]] = self.rng.bytes(_SIZES[code])
                else:
                    b[at:at + _SIZES[code]] = struct.pack("<" + ("B" if code == "c" else code),
                                                          (lo, hi, 0, 1, hi - 1)[pick])
        return with_crc(self._foreign(b))

    # -- the mutations --------------------------------------------------------------------------------------

    def _kind(self) -> str:
        if not self._drawn:
            self._drawn = [self.kinds[i] for i in self.rng.choice(len(self.kinds), size=1024, p=self.p)][::-1]
        return self._drawn.pop()

    def next(self) -> tuple[str, bytes]:
        kind = self._kind()
        self.counts[kind] += 1
        return kind, getattr(self, f"_m_{kind}")()

    def _changed(self, b: bytearray, original: bytes, at: int) -> bytes:
        """``b``, or if the mutation happened to undo itself (two flips of one bit, a byte set to
        its own value) ``b`` with byte ``at`` inverted: a corrupt frame is never the real one."""
        if b == original:
            b[at] ^= 0xFF
        end = _crc_offset(b)
        if end is not None and with_crc(b) == b:  # the corruption kept the CRC valid (a CRC-16 collision, 1 in 65536)
            b[end] ^= 0xFF
        return bytes(b)

    def _m_bitflip(self) -> bytes:
        original = self._pick()
        b = bytearray(original)
        for _ in range(1 + int(self.rng.integers(8))):
            i = int(self.rng.integers(len(b)))
            b[i] ^= 1 << int(self.rng.integers(8))
        return self._changed(b, original, i)

    def _m_bytes(self) -> bytes:
        original = self._pick()
        b = bytearray(original)
        for _ in range(1 + int(self.rng.integers(6))):
            i = int(self.rng.integers(len(b)))
            b[i] = int(self.rng.integers(256))
        return self._changed(b, original, i)

    def _m_length(self) -> bytes:
        original = self._pick()
        b = bytearray(original)
        b[1] = int(self.rng.choice([0, 1, 255, (b[1] + 1) & 0xFF, (b[1] - 1) & 0xFF, int(self.rng.integers(256))]))
        if b[1] == original[1]:
            b[1] ^= 0x80
        return self._changed(b, original, 1) if self.rng.random() < 0.5 else with_crc(self._foreign(b))

    def _m_crc(self) -> bytes:
        original = self._pick()
        b = bytearray(original)
        end = HEADER_V2 + b[1]
        b[end:end + 2] = bytes(self.rng.integers(256, size=2).tolist())
        return self._changed(b, original, end)

    def _m_truncate(self) -> bytes:
        """MAVLink 2 payload truncation with the length byte and CRC fixed (valid: the receiver
        zero-fills), or a datagram cut short (half the time)."""
        b = bytearray(self._pick())
        if self.rng.random() < 0.5:
            # foreign (and its CRC made valid for it) before the cut: a concat's next part may supply
            # the bytes cut off and complete it, and it must not then be a copy of a real peer's frame
            b = bytearray(with_crc(self._foreign(b)))
            return bytes(b[:int(self.rng.integers(1, len(b)))])
        n = b[1]
        keep = int(self.rng.integers(0, n + 1))
        cut = b[:HEADER_V2 + keep] + b[HEADER_V2 + n:HEADER_V2 + n + 2]
        cut[1] = keep
        cut[2] &= 0xFE  # the signature (if any) goes with the cut
        return with_crc(self._foreign(cut))

    def _m_extend(self) -> bytes:
        """Payload longer than the message knows (a newer dialect's extensions), CRC valid."""
        b = bytearray(self._pick())
        n = b[1]
        extra = int(self.rng.integers(1, 255 - n + 1)) if n < 255 else 0
        out = b[:HEADER_V2 + n] + bytearray(self.rng.integers(256, size=extra).tolist()) + b[HEADER_V2 + n:
                                                                                              HEADER_V2 + n + 2]
        out[1] = n + extra
        out[2] &= 0xFE
        return with_crc(self._foreign(out))

    def _m_msgid(self) -> bytes:
        """The payload of one message read as another (a known id, or an unknown one), CRC valid for the new id."""
        b = bytearray(self._pick())
        new = int(self.rng.choice(self._known_ids)) if self.rng.random() < 0.9 else int(self.rng.integers(2**24))
        b[7:10] = new.to_bytes(3, "little")
        return with_crc(self._foreign(b))

    def _m_ids(self) -> bytes:
        b = bytearray(self._pick())
        b[5] = int(self.rng.choice([0, 1, 2, 255, int(self.rng.integers(256))]))
        b[6] = int(self.rng.choice([0, 1, 100, 191, 190, int(self.rng.integers(256))]))
        b[4] = int(self.rng.integers(256))  # sequence
        return with_crc(self._foreign(b))

    def _m_field(self) -> bytes:
        return self._set_field(self._pick(), nonfinite=False)

    def _m_field_nonfinite(self) -> bytes:
        return self._set_field(self._pick(), nonfinite=True)

    def _m_concat(self) -> bytes:
        parts = []
        for _ in range(2 + int(self.rng.integers(4))):
            kind = self._kind()
            parts.append(self._m_replay() if kind in ("concat", "split") else getattr(self, f"_m_{kind}")())
        return b"".join(parts)

    def _m_split(self) -> bytes:
        """The first part of a frame now, its rest in the next ``split`` datagram (a frame across datagrams)."""
        if self._pending_tail is not None:
            tail, self._pending_tail = self._pending_tail, None
            return tail
        b = self._m_replay()
        cut = int(self.rng.integers(1, len(b)))
        self._pending_tail = b[cut:]
        return b[:cut]

    def _m_signed_flag(self) -> bytes:
        """The signed flag set on an unsigned frame with 13 bytes of garbage signature (CRC valid)."""
        b = bytearray(self._pick())
        if b[2] & 1:
            b[-6:] = bytes(self.rng.integers(256, size=6).tolist())  # a forged signature
            return bytes(b)
        b[2] |= 1
        return with_crc(self._foreign(b)) + bytes(self.rng.integers(256, size=SIGNATURE_LEN).tolist())

    def _m_incompat(self) -> bytes:
        b = bytearray(self._pick())
        b[2] |= 1 << int(self.rng.integers(1, 8))  # flags no receiver knows: must be refused
        return with_crc(b)

    def _m_v1(self) -> bytes:
        """The message re-framed as MAVLink 1 (valid CRC; msg ids > 255 cannot be)."""
        b = self._pick()
        msgid = frame_msgid(b)
        if msgid > 255 or b[2] & 1:
            return self._m_bitflip()
        padded, _, size = self._payload_view(b)
        frame = bytearray([MAGIC_V1, size, b[4], b[5], b[6], msgid]) + padded[HEADER_V2:HEADER_V2 + size] + b"\0\0"
        return with_crc(self._foreign(frame))

    def _m_random(self) -> bytes:
        return bytes(self.rng.integers(256, size=int(self.rng.integers(1, 300))).tolist())

    def _m_random_magic(self) -> bytes:
        """Random bytes after a MAVLink 2 magic byte and a plausible length."""
        n = int(self.rng.integers(0, 256))
        body = self.rng.integers(256, size=HEADER_V2 - 2 + n + 2).tolist()
        return bytes([MAGIC_V2, n, *body])

    def _m_replay(self) -> bytes:
        """A real frame unchanged (old data: a replay or a duplicate from another path)."""
        return with_crc(self._foreign(bytearray(self._pick())))


__all__ = ["BLACKOUT", "DOWN", "FLOAT_SPECIALS", "UP", "FaultyLink", "FrameMutator", "LinkFaults", "LinkStats",
           "frame_msgid", "split_frames", "wire_fields", "with_crc"]
