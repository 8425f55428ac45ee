"""A tiny numpy-made policy for the tests that need one on disk (imported by test modules:
pytest puts this directory on sys.path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def tiny_policy(path: Path, residual: bool = False, base_gains: dict | None = None) -> Path:
    """A 5-8-2 tanh actor with random weights (seed 0) saved at ``path``; ``residual``: a correction
    to the guidance law (env.action.base: baseline) with ``base_gains`` (None: the law's defaults)."""
    from formation_bridge.control.policy import mlp_manifest_layers, save_policy

    rng = np.random.default_rng(0)
    layers = mlp_manifest_layers("actor", [5, 8, 2], "tanh")
    weights = {}
    for layer in layers:
        weights[f"{layer['name']}.weight"] = rng.normal(0, 0.5, (layer["outputs"], layer["inputs"])).astype(np.float32)
        weights[f"{layer['name']}.bias"] = np.zeros(layer["outputs"], np.float32)
    manifest = {"architecture": {"layers": layers, "output": "tanh"},
                "observation": {"features": ["rho", "eta_l", "eta_f", "V_l", "V_f"], "offset": [0.0] * 5,
                                "scale": [0.03, 3.0, 3.0, 20.0, 20.0]},
                "action": {"names": ["airspeed_mps", "roll_rad"], "low": [17.5, -0.785], "high": [34.0, 0.785]},
                "control_hz": 20.0}
    if residual:
        manifest["env"] = {"action": {"base": "baseline", "residual_scale": [0.3, 0.3]}}
        if base_gains is not None:
            manifest["env"]["action"]["base_gains"] = base_gains
    return save_policy(path, manifest, weights)
