"""The code stays as readable as it is: ruff clean, and no function more complex than today's.

Complexity is McCabe's (ruff C901). A new function may not exceed :data:`MAX_COMPLEXITY`; the
functions listed in :data:`OVER_THE_LIMIT` are over it today and may only come down (each one
split is a line removed here).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_COMPLEXITY = 15
OVER_THE_LIMIT = {
    ("companion/bridge.py", "run_bridge"): 32,
    ("learning/ppo.py", "train_ppo"): 22,
    ("sim/external_world.py", "update"): 28,
    ("sim/external_world.py", "_on_ext"): 19,
    ("sim/external_world.py", "_fly"): 18,
    ("sim/external_world.py", "run_external_sim"): 25,
}
"""(file under formation_bridge/, function) -> its complexity today, the most it may have."""


def _ruff(*args: str) -> subprocess.CompletedProcess:
    exe = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    if not Path(exe).exists():
        pytest.skip("ruff is not installed (the test extra has it)")
    return subprocess.run([exe, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_ruff_is_clean():
    out = _ruff("check", "formation_bridge", "tests", "scripts")
    assert out.returncode == 0, out.stdout[-3000:]


def test_no_function_grows_more_complex():
    out = _ruff("check", "--select", "C901", "--config", f"lint.mccabe.max-complexity={MAX_COMPLEXITY}",
                "--output-format", "json", "formation_bridge")
    found = {}
    for d in json.loads(out.stdout or "[]"):
        m = re.match(r"`(\w+)` is too complex \((\d+) > \d+\)", d["message"])
        assert m, d["message"]
        found[(Path(d["filename"]).resolve().relative_to(ROOT / "formation_bridge").as_posix(), m.group(1))] = int(
            m.group(2))
    new = {k: v for k, v in found.items() if k not in OVER_THE_LIMIT}
    grown = {k: (OVER_THE_LIMIT[k], v) for k, v in found.items() if k in OVER_THE_LIMIT and v > OVER_THE_LIMIT[k]}
    assert not new, f"functions over complexity {MAX_COMPLEXITY}: {new} (split them)"
    assert not grown, f"functions more complex than they were (limit, now): {grown}"
    gone = sorted(set(OVER_THE_LIMIT) - set(found))
    assert not gone, f"under the limit now, remove from OVER_THE_LIMIT: {gone}"
