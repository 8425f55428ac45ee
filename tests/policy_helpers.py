"""A tiny numpy-made policy for the tests that need one on disk (imported by test modules:
pytest puts this directory on sys.path)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

PAPER_INPUTS = {"rho": 0.03, "eta_l": 3.0, "eta_f": 3.0, "V_l": 20.0, "V_f": 20.0}
"""The paper's five inputs and the scale each is divided by."""


def tiny_policy(path: Path, residual: bool = False, base_gains: dict | None = None,
                extra_features: tuple[str, ...] = ()) -> Path:
    """A 5-8-2 tanh actor with random weights (seed 0) saved at ``path``; ``residual``: a correction
    to the guidance law (env.action.base: baseline) with ``base_gains`` (None: the law's defaults);
    ``extra_features``: observation features after the paper's five (scale 1)."""
    from formation_bridge.control.policy import mlp_manifest_layers, save_policy

    rng = np.random.default_rng(0)
    features = [*PAPER_INPUTS, *extra_features]
    layers = mlp_manifest_layers("actor", [len(features), 8, 2], "tanh")
    weights = {}
    for layer in layers:
        weights[f"{layer['name']}.weight"] = rng.normal(0, 0.5, (layer["outputs"], layer["inputs"])).astype(np.float32)
        weights[f"{layer['name']}.bias"] = np.zeros(layer["outputs"], np.float32)
    manifest = {"architecture": {"layers": layers, "output": "tanh"},
                "observation": {"features": features, "offset": [0.0] * len(features),
                                "scale": [*PAPER_INPUTS.values(), *[1.0] * len(extra_features)]},
                "action": {"names": ["airspeed_mps", "roll_rad"], "low": [17.5, -0.785], "high": [34.0, 0.785]},
                "control_hz": 20.0}
    if any(f.startswith("intent_") for f in extra_features):  # trained with the leader sending its intent
        manifest["env"] = {"leader_intent_hz": 2.0, "observation": features}
    if residual:
        manifest["env"] = {"action": {"base": "baseline", "residual_scale": [0.3, 0.3]}}
        if base_gains is not None:
            manifest["env"]["action"]["base_gains"] = base_gains
    return save_policy(path, manifest, weights)
