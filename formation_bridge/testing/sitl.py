"""An ArduPlane SITL binary as test equipment: where it is, a free instance, a run of it.

Used by ``tests/test_sitl.py`` and ``scripts/bench_sitl.py``: the binary is
``$FORMATION_BRIDGE_ARDUPLANE``, else ``../shared/sitl/arduplane`` beside the repository, with
``plane.parm`` (ArduPilot's ``Tools/autotest/models/plane.parm``) next to it.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def arduplane_binary() -> Path:
    return Path(os.environ.get("FORMATION_BRIDGE_ARDUPLANE") or ROOT.parent / "shared" / "sitl" / "arduplane")


def usable(binary: Path) -> bool:
    """An executable with ``plane.parm`` beside it."""
    return binary.is_file() and os.access(binary, os.X_OK) and (binary.parent / "plane.parm").is_file()


def free_instance(first: int, last: int) -> int:
    """A SITL instance number in ``[first, last)`` (``-I N``: TCP 5760 + 10 N) whose three ports are free."""
    for n in range(first, last):
        socks = []
        try:
            for port in (5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return n
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no free SITL instance between -I {first} and -I {last - 1}")


@contextlib.contextmanager
def run_sitl(binary: Path, instance: int, cwd: Path) -> Iterator[str]:
    """SITL's ``plane`` booted fresh (``-w``, realtime) in ``cwd`` (it writes ``eeprom.bin`` and
    ``logs/`` there); yields its SERIAL0 connection string; stopped with its process group."""
    sitl = subprocess.Popen([str(binary), "--model", "plane", "--speedup", "1", "-w", "-I", str(instance),
                             "--defaults", str(binary.parent / "plane.parm")], cwd=cwd, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)  # its own process group
    try:
        yield f"tcp:127.0.0.1:{5760 + 10 * instance}"
    finally:
        os.killpg(sitl.pid, signal.SIGTERM)
        try:
            sitl.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(sitl.pid, signal.SIGKILL)
            sitl.wait(10)
