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


BLOCKER = '''\
import os, sys
_blocked = [b for b in os.environ.get("FB_BLOCKED_IMPORTS", "").split(",") if b]
class _Blocked:
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + ".") for b in _blocked):
            raise ImportError(f"{name} is blocked (FB_BLOCKED_IMPORTS)")
        return None
sys.meta_path.insert(0, _Blocked())
'''
"""A ``sitecustomize`` that makes importing the named modules fail, in every process started with it."""


def _blocked_env(tmp_path, blocked: list[str]) -> dict:
    import os
    from pathlib import Path

    site = tmp_path / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(BLOCKER)
    root = Path(__file__).resolve().parents[1]
    path = os.pathsep.join([str(site), str(root), os.environ.get("PYTHONPATH", "")])
    return {**os.environ, "PYTHONPATH": path, "FB_BLOCKED_IMPORTS": ",".join(blocked)}


def test_the_blocker_blocks(tmp_path):
    """(The guard the run-time tests below rely on: a blocked import fails in the child.)"""
    env = _blocked_env(tmp_path, ["torch", "gymnasium"])
    proc = subprocess.run([sys.executable, "-c", "import gymnasium"], env=env, capture_output=True, text=True)
    assert proc.returncode != 0 and "blocked" in proc.stderr


def test_sim_and_replay_run_without_torch_gymnasium_or_the_training_code(tmp_path):
    """SPEC: the companion side runs without torch or gymnasium. ``sim`` (its world, its bridge process
    and the default policy) flies with both blocked in every process; ``replay`` re-runs the flight
    with the whole learning package blocked too."""
    import json

    env = _blocked_env(tmp_path, ["torch", "gymnasium", "optuna"])
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "sim", "--duration", "8", "--no-plots", "--json",
                           "--out", str(tmp_path / "runs")], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    run_dir = json.loads(proc.stdout)["run_dir"]
    env = _blocked_env(tmp_path, ["torch", "gymnasium", "optuna", "formation_bridge.learning"])
    proc = subprocess.run([sys.executable, "-m", "formation_bridge", "replay", f"{run_dir}/mavlink.tlog", "--json"],
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["commands_compared"] > 100


def test_fly_runs_without_torch_gymnasium_or_the_training_code(tmp_path):
    """``fly`` (the default policy, against the simulated FC in its own, unblocked process) with torch,
    gymnasium and the whole learning package blocked."""
    import json

    from test_fly import FcProcess, fly_cmd, near_scenario, url

    scenario = near_scenario(tmp_path, duration=12)
    fc = FcProcess(tmp_path, scenario)
    env = _blocked_env(tmp_path, ["torch", "gymnasium", "optuna", "formation_bridge.learning"])
    try:
        proc = subprocess.run(fly_cmd("--connect", url(fc.ports["follower"]), "--sensor", url(fc.ports["sensor"]),
                                      "--leader", url(fc.ports["leader"]), "--scenario", str(scenario),
                                      "--log", str(tmp_path / "run"), "--idle-timeout", "2", "--json"),
                              env=env, capture_output=True, text=True, timeout=120)
        fc.wait_done(30)
    finally:
        fc.close()
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["autopilot_heard"]


LAYERS = {
    "top": {"physics"},  # the shared vocabulary: config, errors, files, paths, scenarios, sensors, metrics
    "physics": set(),
    "sim": {"physics"},
    "control": {"physics"},
    "companion": {"control", "physics"},
    "learning": {"sim", "control", "physics"},
    "commands": {"sim", "control", "learning", "companion", "physics"},
    "testing": {"companion"},
}
"""Who may import whom (docs/architecture.md): every layer may import the top-level modules too."""

EXCEPTIONS = {
    # the simulated flight controllers speak MAVLink: the codec and signing are their vocabulary too
    ("sim", "formation_bridge.companion.codec"): "MAVLink encoding",
    ("sim", "formation_bridge.companion"): "from formation_bridge.companion import codec/signing",
    ("sim", "formation_bridge.companion.signing"): "MAVLink signing",
    # the world of `sim --follower-endpoint` also runs that command: the bridge process, the run directory
    ("sim/external_world.py", "formation_bridge.companion.bridge"): "starts the bridge",
    ("sim/external_world.py", "formation_bridge.commands.simulate"): "the sim command's run directory",
    ("sim/external_world.py", "formation_bridge.learning.env"): "initial conditions as the env draws them",
    ("sim/external_world.py", "formation_bridge.learning.evaluate"): "the metrics of eval",
    ("sim/flight_controller.py", "formation_bridge.learning.env"): "its world as the env builds it",
    # python -m formation_bridge is the command line
    ("__main__.py", "formation_bridge.commands.cli"): "the entry point",
    # type hints only, and Policy.env_config: the env a policy is evaluated in (eval, not flight)
    ("control/baseline.py", "formation_bridge.learning.env"): "TYPE_CHECKING only",
    ("control/policy.py", "formation_bridge.learning.env"): "Policy.env_config (eval)",
}
"""Edges outside LAYERS, each with its reason: a new one must be added here, with a reason, or avoided."""


def _imports():
    """(layer, file, imported module) for every formation_bridge import, function-level ones included."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "formation_bridge"
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root)
        layer = rel.parts[0] if len(rel.parts) > 1 else "top"
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("formation_bridge"):
                names = ([f"formation_bridge.{a.name}" for a in node.names] if node.module == "formation_bridge"
                         else [node.module])
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names if a.name.startswith("formation_bridge")]
            else:
                continue
            for name in names:
                yield layer, rel.as_posix(), name


def test_every_import_follows_the_layers():
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "formation_bridge"
    bad = []
    for layer, rel, name in _imports():
        parts = name.split(".")
        target = parts[1] if len(parts) > 1 and (root / parts[1]).is_dir() else "top"
        if target in (layer, "top") or target in LAYERS[layer]:
            continue
        if (layer, name) in EXCEPTIONS or (rel, name) in EXCEPTIONS:
            continue
        bad.append(f"{rel} imports {name}")
    assert not bad, "imports against docs/architecture.md's layers:\n" + "\n".join(bad)
    assert set(LAYERS) - {"top"} == {p.name for p in root.iterdir() if (p / "__init__.py").is_file()}
