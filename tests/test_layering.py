"""The functional core imports none of the edge libraries (STYLE: functional core, I/O shell)."""

import subprocess
import sys

CORE = ["formation_bridge", "formation_bridge.relative", "formation_bridge.kinematic", "formation_bridge.scenarios",
        "formation_bridge.sensors", "formation_bridge.observations", "formation_bridge.rewards",
        "formation_bridge.config", "formation_bridge.cli"]


def test_core_imports_no_torch_jsbsim_or_pymavlink():
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in CORE)
        + "bad = [m for m in ('torch', 'jsbsim', 'pymavlink') if m in sys.modules]\n"
        + "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"core modules imported {out}"


def test_companion_side_never_imports_torch():
    """SPEC: sim, fly and replay run on numpy and pymavlink alone (the bridge runs the numpy policy)."""
    modules = ["formation_bridge.bridge", "formation_bridge.simrun", "formation_bridge.fc_sim",
               "formation_bridge.flyrun", "formation_bridge.signing", "formation_bridge.policy",
               "formation_bridge.estimator", "formation_bridge.mavlink_codec",
               "formation_bridge.baseline", "formation_bridge.replay"]
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('torch' in sys.modules)\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
