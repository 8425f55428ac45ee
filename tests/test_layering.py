"""The functional core imports none of the edge libraries (STYLE: functional core, I/O shell)."""

import subprocess
import sys

CORE = ["formation_bridge", "formation_bridge.physics.relative", "formation_bridge.sim.kinematic",
        "formation_bridge.scenarios",
        "formation_bridge.sensors", "formation_bridge.control.observations", "formation_bridge.learning.rewards",
        "formation_bridge.config", "formation_bridge.commands.cli"]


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
    modules = ["formation_bridge.companion.bridge", "formation_bridge.commands.simulate",
               "formation_bridge.sim.flight_controller",
               "formation_bridge.commands.fly", "formation_bridge.companion.signing", "formation_bridge.control.policy",
               "formation_bridge.control.estimator", "formation_bridge.companion.codec",
               "formation_bridge.control.baseline", "formation_bridge.companion.replay"]
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('torch' in sys.modules)\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
