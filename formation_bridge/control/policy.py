"""The policy artefact and its numpy inference (what a companion computer runs; no torch).

A policy directory holds

- ``policy.safetensors`` — the actor's weights, float32, no pickle;
- ``policy.yaml`` — the manifest: the layer list (names, sizes, activations), the output
  squashing, the observation layout (feature names, units, normalisation), the action
  names and scaling, the control rate, the env/training configuration, preset, seed, git
  commit and evaluation metrics.

:func:`load_policy` parses the YAML with ``safe_load`` and the weights with safetensors
(neither executes code) and refuses any mismatch between the two with an InputError that
names the tensor or key. :func:`save_policy` writes a new directory atomically: a reader
never sees a half-written policy under its final name.

Forward pass: ``x = (obs - offset) / scale``; each layer ``x = act(x W^T + b)``; the output
is squashed to [-1, 1] (``tanh``, or ``sigmoid`` mapped by 2s - 1: the paper's sigmoid +
scaling layer), then scaled per action: ``low + (a + 1) / 2 (high - low)``.

A residual policy (manifest ``env.action.base: baseline``) learned a correction to the
guidance law of :mod:`formation_bridge.control.guidance`: :meth:`Policy.applied_action` adds
``env.action.residual_scale`` times the network's output to the law's action (gains from
``env.action.base_gains``), exactly as the env did in training.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from formation_bridge.config import FieldError, from_dict, require
from formation_bridge.control.guidance import (
    GuidanceGains,
    compose_residual,
    guidance_action,
    guidance_action_scalar,
)
from formation_bridge.control.observations import FEATURES, observation_size
from formation_bridge.errors import InputError
from formation_bridge.files import write_directory_atomically

FORMAT = "formation_bridge.control.policy/2"
"""The manifest's format; a manifest of another format is refused (:func:`_check_manifest`)."""
WEIGHTS = "policy.safetensors"
MANIFEST = "policy.yaml"


# -- the manifest: what inference reads, checked by the config system (frozen dataclasses + require) --


@dataclass(frozen=True)
class Layer:
    """One dense layer: weights ``name``.weight (outputs x inputs) and ``name``.bias, then its activation."""

    name: str
    inputs: int
    outputs: int
    activation: Literal["relu", "tanh", "none"]

    def __post_init__(self) -> None:
        require(self.inputs > 0 and self.outputs > 0, "", "inputs and outputs must be positive integers")


@dataclass(frozen=True)
class Architecture:
    """The actor: its layers in order, the output squashing, and the anchor (``anchor_zero``: the
    observation entries set to 0 for the anchored term, :meth:`Policy.act`)."""

    layers: tuple[Layer, ...]
    output: Literal["tanh", "sigmoid"]
    anchor_zero: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        require(len(self.layers) > 0, "layers", "must be a non-empty list")
        for i, (prev, layer) in enumerate(itertools.pairwise(self.layers), start=1):
            require(layer.inputs == prev.outputs, f"layers[{i}].inputs",
                    f"{layer.inputs} does not match the previous layer's {prev.outputs} outputs")
        n_in, anchor = self.layers[0].inputs, self.anchor_zero or ()
        require(all(0 <= i < n_in for i in anchor) and len(set(anchor)) == len(anchor), "anchor_zero",
                f"must be a list of distinct observation indices in [0, {n_in})")


@dataclass(frozen=True)
class ObservationLayout:
    """The actor's input: the features in order (``prev_action`` spans the action's size), their
    units, and the normalisation ``(obs - offset) / scale``."""

    features: tuple[str, ...]
    offset: tuple[float, ...]
    scale: tuple[float, ...]
    units: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        require(all(s > 0 for s in self.scale), "scale", "must be positive numbers")
        unknown = [f for f in self.features if f != "prev_action" and f not in FEATURES]
        if unknown:
            raise FieldError("features", f"unknown feature {unknown[0]!r} (known: {', '.join(FEATURES)}, prev_action)")


@dataclass(frozen=True)
class ActionLayout:
    """The actor's output: the action names and the range [low, high] each is scaled to from [-1, 1]."""

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        missing = [n for n in ("airspeed_mps", "roll_rad") if n not in self.names]
        if missing:
            raise FieldError("names", f"must include {missing[0]!r} (a flight controller takes airspeed and roll)")


@dataclass(frozen=True)
class BaseLaw:
    """The base law of ``env.action``: a residual policy (``baseline``) adds ``residual_scale`` times
    its output to the action of the guidance law with ``base_gains`` (the law's defaults if absent)."""

    base: Literal["none", "baseline"] = "none"
    residual_scale: tuple[float, ...] = ()
    base_gains: GuidanceGains = field(default_factory=GuidanceGains)


@dataclass(frozen=True)
class PolicyManifest:
    """The fields of ``policy.yaml`` that inference reads, each checked against the others (the
    rest of the manifest is the run's record: preset, seed, configs, metrics). ``env`` is the
    configuration the policy was trained in; its ``action``'s base law is checked here."""

    architecture: Architecture
    observation: ObservationLayout
    action: ActionLayout
    control_hz: float
    env: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n_in, n_out = self.architecture.layers[0].inputs, self.architecture.layers[-1].outputs
        obs, act = self.observation, self.action
        require(len(obs.offset) == len(obs.scale) == n_in, "observation",
                f"offset/scale need {n_in} entries, the first layer's inputs")
        size = observation_size(obs.features, n_out)
        require(size == n_in, "observation.features", f"make {size} inputs; the first layer takes {n_in}")
        for key in ("names", "low", "high"):
            require(len(getattr(act, key)) == n_out, f"action.{key}",
                    f"must be a list of {n_out} entries, the last layer's outputs")
        require(all(lo < hi for lo, hi in zip(act.low, act.high, strict=True)), "action",
                "needs low < high for every action")
        require(self.control_hz > 0, "control_hz", "must be a positive number")
        law = self.base_law()
        if law.base == "baseline":
            scale = law.residual_scale
            require(len(scale) == n_out and all(0 < v <= 2 for v in scale), "env.action.residual_scale",
                    f"must be {n_out} numbers in (0, 2] for a residual policy")
            require(act.names[:2] == ("airspeed_mps", "roll_rad") and act.low[1] == -act.high[1], "action",
                    "a residual policy acts on [airspeed_mps, roll_rad] with a symmetric roll range")

    def base_law(self) -> BaseLaw:
        """The base law of ``env.action`` (its other fields are the env's, not inference's)."""
        action = self.env.get("action", {})
        if isinstance(action, dict):
            action = {k: v for k, v in action.items() if k in _BASE_LAW_FIELDS}
        return from_dict(BaseLaw, action, _path="env.action")


_BASE_LAW_FIELDS = frozenset(f.name for f in dataclasses.fields(BaseLaw))
_MANIFEST_FIELDS = frozenset(f.name for f in dataclasses.fields(PolicyManifest))


def _activation(name: str, x: np.ndarray) -> np.ndarray:
    if name == "relu":
        return np.maximum(x, 0.0)
    if name == "tanh":
        return np.tanh(x)
    return x


def squash(output: str, x: np.ndarray) -> np.ndarray:
    """Network output -> [-1, 1]."""
    if output == "tanh":
        return np.tanh(x)
    # 2 sigmoid(x) - 1 == tanh(x / 2), written the stable way
    return np.tanh(0.5 * x)


class Policy:
    """A loaded policy: ``act`` maps observations (N, F) to actions in [-1, 1] (N, A)."""

    def __init__(self, manifest: dict[str, Any], weights: dict[str, np.ndarray], source: str = "") -> None:
        self.manifest = manifest
        self.source = source
        self.layers = [Layer(**layer) for layer in manifest["architecture"]["layers"]]
        self.output = manifest["architecture"]["output"]
        anchor = manifest["architecture"].get("anchor_zero")
        self.anchor_zero = None if not anchor else np.asarray(anchor, dtype=np.intp)
        """Observation entries set to 0 for the anchor (:meth:`act`); None: no anchor."""
        obs = manifest["observation"]
        self.features = tuple(obs["features"])
        self.obs_offset = np.asarray(obs["offset"], dtype=np.float64)
        self.obs_scale = np.asarray(obs["scale"], dtype=np.float64)
        act = manifest["action"]
        self.action_names = tuple(act["names"])
        self.action_low = np.asarray(act["low"], dtype=np.float64)
        self.action_high = np.asarray(act["high"], dtype=np.float64)
        self.control_hz = float(manifest["control_hz"])
        env = manifest.get("env") if isinstance(manifest.get("env"), dict) else {}
        base = env.get("action") if isinstance(env.get("action"), dict) else {}
        self.base = base.get("base", "none")
        self.residual_scale = np.asarray(base.get("residual_scale", []), dtype=np.float64)
        self.base_gains = None
        if self.base != "none":  # checked by _check_manifest; missing gains are the law's defaults
            self.base_gains = from_dict(GuidanceGains, base.get("base_gains", {}), source=source)
            names = self.action_names
            i_v, i_phi = names.index("airspeed_mps"), names.index("roll_rad")
            self._base_limits = ((float(self.action_low[i_v]), float(self.action_high[i_v])),
                                 float(self.action_high[i_phi]))
            """The base law's airspeed range and roll limit: the action's scaling."""
        # float64 copies: the forward pass runs in double precision (torch trains in float32;
        # the difference is ~1e-7 on the outputs).
        self._params = [(weights[f"{layer.name}.weight"].astype(np.float64),
                         weights[f"{layer.name}.bias"].astype(np.float64), layer.activation) for layer in self.layers]
        self._identity_norm = bool(np.all(self.obs_offset == 0.0) and np.all(self.obs_scale == 1.0))
        """(obs - 0) / 1 is obs exactly: :meth:`_pre` skips it."""

    @property
    def observation_size(self) -> int:
        return self.layers[0].inputs

    @property
    def action_size(self) -> int:
        return self.layers[-1].outputs

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Observations (N, F) or (F,) -> actions in [-1, 1]. Non-finite observations are refused.

        An anchored network (``architecture.anchor_zero``: observation indices, the set-point
        errors) outputs ``squash(f(o) - f(o0))``, ``o0`` = ``o`` with those entries at 0: exactly 0
        wherever the errors are 0, so a residual leaves its base law's steady state alone."""
        x = np.asarray(obs, dtype=np.float64)
        if not np.all(np.isfinite(x)):
            raise ValueError("Policy.act: observation contains NaN or inf")
        if self.anchor_zero is None:
            return squash(self.output, self._pre(x))
        rows = x.reshape(-1, x.shape[-1])
        anchored = rows.copy()
        anchored[:, self.anchor_zero] = 0.0
        both = self._pre(np.concatenate([rows, anchored]))  # one pass for the two
        n = len(rows)
        diff = both[:n] - both[n:]
        # A row already at zero error is its own anchor: 0 by definition. (The one pass puts a row
        # and its anchored copy in different BLAS tiles, whose rounding can differ by ~1e-17.)
        diff[~rows[:, self.anchor_zero].any(axis=1)] = 0.0
        return squash(self.output, diff).reshape(*x.shape[:-1], self.action_size)

    def act_one(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` for one observation (F,) or (1, F) -> (A,), bit for bit the same, with a
        third of the numpy calls (the bridge's tick, where each call's fixed cost dominates)."""
        row = np.asarray(obs, dtype=np.float64).reshape(-1)
        if not np.isfinite(row).all():
            raise ValueError("Policy.act: observation contains NaN or inf")
        anchor = self.anchor_zero
        if anchor is None:
            x = row[None, :]
        else:
            x = np.array([row, row])  # the observation and its anchor, as act's one pass stacks them
            x[1, anchor] = 0.0
        x = self._pre(x)
        if anchor is None:
            return squash(self.output, x[0])
        if not row[anchor].any():  # at zero error the observation is its own anchor: exactly 0
            return np.zeros(self.action_size)
        return squash(self.output, x[0] - x[1])

    def _pre(self, obs: np.ndarray) -> np.ndarray:
        """The network before its output squashing."""
        x = obs if self._identity_norm else (obs - self.obs_offset) / self.obs_scale
        for w, b, activation in self._params:
            x = _activation(activation, x @ w.T + b)
        return x

    def applied_action(self, obs: np.ndarray, inputs) -> np.ndarray:
        """The action the flight controller gets, in [-1, 1] (N, A): the network's, or for a
        residual policy the guidance law's on ``inputs`` (:class:`ObsInputs`) plus the correction."""
        a = self.act(obs)
        if self.base == "none":
            return a
        return compose_residual(guidance_action(inputs, *self._base_limits, self.base_gains), a, self.residual_scale)

    def applied_action_one(self, obs: np.ndarray, inputs) -> np.ndarray:
        """:meth:`applied_action` for one world whose ``inputs`` are floats (the bridge's tick): the
        base law in scalar math (:func:`guidance_action_scalar`, equal to the array law to rounding).
        Returns (A,)."""
        a = self.act_one(obs)
        if self.base == "none":
            return a
        base = guidance_action_scalar(*inputs[:7], inputs.r_d, inputs.eta_l_d, inputs.xi_f_d, self.base_gains,
                                      *self._base_limits, inputs.airspeed_error_l, inputs.airspeed_target_age_l,
                                      inputs.turn_rate_l, inputs.bias_along, inputs.bias_cross)
        # compose_residual in floats: the same two roundings per entry as its numpy version
        return np.array([min(max(b + s * min(max(r, -1.0), 1.0), -1.0), 1.0)
                         for b, s, r in zip(base, self.residual_scale.tolist(), a.tolist(), strict=True)])

    def env_config(self, source: str | None = None):
        """The manifest's ``env`` as an :class:`~formation_bridge.learning.env.EnvConfig` (what to evaluate it
        in), its base law's gains those this policy flies. The
        sensor it trained behind (the ``default`` preset's ``estimate``) is dropped: a scenario is
        scored behind its own sensor (noise, rate, dropouts, latency), as ``sim`` and the bridge
        fly it, unless the caller names one (``eval --noise``)."""
        from dataclasses import replace

        from formation_bridge.learning.env import EnvConfig

        config = from_dict(EnvConfig, self.manifest.get("env", {}), source=source or f"{self.source}: env")
        config = replace(config, sensor=None)
        if self.base_gains is not None:
            config = replace(config, action=replace(config.action, base_gains=self.base_gains))
        return config

    def scale(self, action: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1] -> physical commands in [low, high] (units in ``action_names``)."""
        a = np.clip(action, -1.0, 1.0)
        return self.action_low + 0.5 * (a + 1.0) * (self.action_high - self.action_low)


# -- the manifest ---------------------------------------------------------------------------------


def manifest_tensors(manifest: dict[str, Any]) -> dict[str, tuple[int, ...]]:
    """Tensor names and shapes the manifest's architecture implies."""
    out = {}
    for layer in manifest["architecture"]["layers"]:
        out[f"{layer['name']}.weight"] = (layer["outputs"], layer["inputs"])
        out[f"{layer['name']}.bias"] = (layer["outputs"],)
    return out


def _check_manifest(m: Any, source: str) -> PolicyManifest:
    """The manifest's format, then its fields (:class:`PolicyManifest`); InputError names the key."""
    if not isinstance(m, dict):
        raise InputError("not a policy manifest (expected a mapping)", source=source)
    if m.get("format") != FORMAT:
        raise InputError(f"is {m.get('format')!r}, this version reads {FORMAT!r}: retrain the policy "
                         "(formation-bridge train, the preset in its manifest) or use a shipped one",
                         source=source, key="format")
    return from_dict(PolicyManifest, {k: v for k, v in m.items() if k in _MANIFEST_FIELDS}, source=source)


def load_policy(directory: str | Path) -> Policy:
    """Load and check a policy directory (no code executed: YAML safe_load + safetensors)."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError("no such policy directory", source=str(d))
    mpath, wpath = d / MANIFEST, d / WEIGHTS
    for p in (mpath, wpath):
        if not p.is_file():
            raise InputError(f"missing {p.name}", source=str(d))
    try:
        manifest = yaml.safe_load(mpath.read_text(encoding="utf-8"))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise InputError(f"not valid YAML ({err.__class__.__name__})", source=str(mpath)) from None
    _check_manifest(manifest, str(mpath))
    digest = manifest.get("weights_sha256")
    if digest is not None and digest != _sha256(wpath):
        raise InputError("weights do not match the manifest (weights_sha256 differs): the pair was not written "
                         "together or the file is corrupted", source=str(wpath))
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    try:
        weights = load_file(str(wpath))
    except (SafetensorError, OSError, ValueError) as err:
        raise InputError(f"corrupted weights file ({err})", source=str(wpath)) from None
    expected = manifest_tensors(manifest)
    missing = sorted(set(expected) - set(weights))
    extra = sorted(set(weights) - set(expected))
    if missing:
        raise InputError(f"tensor {missing[0]} of the manifest is not in the weights file "
                         f"({len(missing)} missing)", source=str(wpath))
    if extra:
        raise InputError(f"tensor {extra[0]} is not in the manifest ({len(extra)} extra)", source=str(wpath))
    for name, shape in expected.items():
        w = weights[name]
        if tuple(w.shape) != shape:
            raise InputError(f"tensor {name} has shape {list(w.shape)}, the manifest says {list(shape)}",
                             source=str(wpath))
        if w.dtype != np.float32:
            raise InputError(f"tensor {name} is {w.dtype}, expected float32", source=str(wpath))
        if not np.all(np.isfinite(w)):
            raise InputError(f"tensor {name} contains NaN or inf", source=str(wpath))
    return Policy(manifest, weights, source=str(d))


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _plain(obj: Any) -> Any:
    """YAML-safe plain data (numpy scalars and tuples converted)."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def save_policy(directory: str | Path, manifest: dict[str, Any], weights: dict[str, np.ndarray]) -> Path:
    """Write a policy directory atomically (temp dir + rename); replaces an existing one."""
    from safetensors.numpy import save_file

    manifest = _plain({"format": FORMAT, **manifest})
    _check_manifest(manifest, "save_policy")
    expected = manifest_tensors(manifest)
    if set(expected) != set(weights):
        raise ValueError(f"weights {sorted(weights)} do not match the manifest's {sorted(expected)}")
    def write(tmp: Path) -> None:
        save_file({k: np.ascontiguousarray(v, dtype=np.float32) for k, v in weights.items()}, str(tmp / WEIGHTS))
        manifest["weights_sha256"] = _sha256(tmp / WEIGHTS)
        (tmp / MANIFEST).write_text(yaml.safe_dump(manifest, sort_keys=False), encoding="utf-8")

    return write_directory_atomically(directory, write)


def mlp_manifest_layers(prefix: str, sizes: list[int], hidden_activation: str = "relu") -> list[dict[str, Any]]:
    """Layer list of a plain MLP with ``sizes`` = [in, h1, ..., out] (last layer: no activation)."""
    return [{"name": f"{prefix}.{i}", "inputs": a, "outputs": b,
             "activation": hidden_activation if i < len(sizes) - 2 else "none"}
            for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True))]
