"""Training: DDPG (the paper's algorithm) and TD3, CleanRL-style, as an importable function.

:func:`train` reads top to bottom like the algorithm, one function per step: set up
(seeds, worlds, :class:`Learner`, replay buffer, resume), then per step of N batched worlds
:func:`explore` (the actor plus exploration noise), :func:`store` the transitions and
:func:`learn`: sample a batch, regress the critic(s) on the Bellman target (:func:`td_target`),
update the actor along dQ/da (every ``policy_delay`` critic steps), Polyak-average the targets
(:func:`update`); evaluate, checkpoint and export the policy on their schedules. Names follow
the papers: ``actor``, ``qf1``/``qf2``, ``target_actor``, ``gamma``, ``tau``.

- Actions live in [-1, 1] inside the learner and are scaled per dimension by the env (so the
  asymmetric airspeed range is never clamped with a scalar bound, the CleanRL TD3 bug).
- Time-limit truncation bootstraps: only ``terminated`` zeroes the target's next-state value.
- One seed reaches every generator: the env's, the exploration noise's, the replay sampler's
  (numpy, spawned from one SeedSequence) and torch's (network init, target noise).
- This is the only module (with ``formation_bridge.torch_nets``) that imports torch.
"""

from __future__ import annotations

import copy
import csv
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
import yaml
from torch import nn

from formation_bridge import paths
from formation_bridge.config import from_dict, merge_dicts, read_yaml, require, to_dict
from formation_bridge.control.observations import FEATURES
from formation_bridge.control.policy import Policy, mlp_manifest_layers, save_policy
from formation_bridge.errors import InputError
from formation_bridge.files import write_directory_atomically
from formation_bridge.learning.env import EnvConfig, FormationVecEnv
from formation_bridge.learning.evaluate import evaluate_controller
from formation_bridge.learning.interrupts import StopRequest
from formation_bridge.learning.ppo import PPOConfig


@dataclass(frozen=True)
class TrainConfig:
    """Every hyper-parameter of a training run (the preset files give a reason for each value)."""

    algorithm: Literal["ddpg", "td3"] = "td3"
    """DDPG (one critic, no target smoothing, actor every step) or TD3 (twin critics, target
    policy smoothing, delayed actor)."""
    actor_hidden: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor MLP (ReLU between)."""
    actor_output: Literal["sigmoid", "tanh"] = "tanh"
    """Output squashing; sigmoid is mapped to [-1, 1] by 2s - 1 (the paper's sigmoid + scaling)."""
    actor_zero_output: bool = False
    """Start the actor's last layer at zero, so a tanh actor outputs exactly 0 at first: a residual
    policy (env.action.base) then starts as its base law (Silver et al. 2018, residual policy learning)."""
    actor_anchor: bool = False
    """Anchor the actor at zero set-point error: it outputs squash(f(o) - f(o0)), o0 = o with every
    set-point error feature (``e_*``) at 0, so it is exactly 0 there whatever it learns. A residual
    policy then leaves its base law's steady state alone (the law is exact on a steady leader) and
    corrects only away from the set-point; without it a learned residual's small standing output
    became a standing azimuth error (0.40 vs the law's 0.25 deg in 6-DOF, docs/learning.md)."""
    critic: Literal["paper", "mlp"] = "mlp"
    """paper: obs FC256-ReLU-FC400 + action FC400, added, ReLU, Q. mlp: concat(obs, action) MLP."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the mlp critic (ignored by the paper critic)."""
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    """Discount per control step."""
    tau: float = 0.005
    """Polyak factor of the target networks."""
    batch_size: int = 256
    buffer_size: int = 1_000_000
    total_steps: int = 400_000
    """Environment steps, summed over the batched worlds."""
    n_envs: int = 1
    """Worlds stepped together."""
    random_steps: int = 0
    """Initial steps with uniformly random actions (summed over worlds)."""
    learning_starts: int = 1000
    """Steps stored before the first update."""
    updates_per_step: float = 1.0
    """Gradient updates per environment step (summed over worlds); fractions are accumulated."""
    exploration: Literal["gaussian", "ou"] = "gaussian"
    exploration_sigma: tuple[float, ...] = (0.1,)
    """Noise std in normalised action units, one value for all dimensions or one per dimension."""
    ou_theta: float = 0.15
    """Mean attraction of the Ornstein-Uhlenbeck noise, per step."""
    policy_delay: int = 2
    """TD3: critic updates per actor update (DDPG: 1)."""
    critic_warmup_updates: int = 0
    """Critic-only updates before the actor's first: a residual policy must not move off its base
    law on the gradient of an untrained critic (residual policy learning's burn-in)."""
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    eval_every_steps: int = 50_000
    eval_episodes: int = 8
    checkpoint_every_steps: int = 50_000
    torch_threads: int = 2

    def __post_init__(self) -> None:
        for name in ("actor_lr", "critic_lr", "tau", "updates_per_step", "ou_theta"):
            require(getattr(self, name) > 0, name, f"must be > 0 (got {getattr(self, name)})")
        require(0 < self.gamma < 1, "gamma", f"must be in (0, 1) (got {self.gamma})")
        require(self.tau <= 1, "tau", f"must be <= 1 (got {self.tau})")
        for name in ("batch_size", "buffer_size", "total_steps", "n_envs", "policy_delay", "eval_every_steps",
                     "eval_episodes", "checkpoint_every_steps", "torch_threads"):
            require(getattr(self, name) >= 1, name, f"must be >= 1 (got {getattr(self, name)})")
        require(self.random_steps >= 0 and self.learning_starts >= 0, "learning_starts", "must be >= 0")
        require(self.critic_warmup_updates >= 0, "critic_warmup_updates", "must be >= 0")
        require(all(h >= 1 for h in self.actor_hidden) and len(self.actor_hidden) >= 1, "actor_hidden",
                "needs positive widths")
        require(len(self.exploration_sigma) >= 1 and all(s >= 0 for s in self.exploration_sigma),
                "exploration_sigma", "needs values >= 0")
        require(self.target_noise >= 0 and self.target_noise_clip >= 0, "target_noise", "must be >= 0")


@dataclass(frozen=True)
class Preset:
    name: str
    env: EnvConfig
    train: TrainConfig | None = None
    """An off-policy run (DDPG/TD3, this module)."""
    ppo: PPOConfig | None = None
    """An on-policy run (PPO, :mod:`formation_bridge.learning.ppo`); exactly one of ``train`` and ``ppo``."""
    description: str = ""

    def __post_init__(self) -> None:
        require((self.train is None) != (self.ppo is None), "train", "a preset has exactly one of train: and ppo:")


# -- presets -----------------------------------------------------------------------------------


def preset_names() -> list[str]:
    return sorted(p.stem for p in paths.presets_dir().glob("*.yaml"))


def load_preset(name_or_file: str | Path, config_file: str | Path | None = None,
                overrides: dict[str, Any] | None = None) -> Preset:
    """A shipped preset by name (configs/presets/NAME.yaml) or a preset file, with an optional
    YAML of partial overrides (``{env: {...}, train: {...}}``) merged on top."""
    p = Path(name_or_file)
    if not (p.suffix in (".yaml", ".yml") and p.exists()):
        p = paths.presets_dir() / f"{name_or_file}.yaml"
        if not p.exists():
            raise InputError(f"unknown preset (known: {', '.join(preset_names())})", source=str(name_or_file))
    data = read_yaml(p)
    source = str(p)
    if config_file is not None:
        extra = read_yaml(config_file)
        if not isinstance(extra, dict):
            raise InputError("must be a mapping with env: and/or train:", source=str(config_file))
        data = merge_dicts(data or {}, extra)
        source = f"{p} + {config_file}"
    if overrides:
        data = merge_dicts(data or {}, overrides)
    preset = from_dict(Preset, data, source=source)
    if preset.train is not None and preset.train.actor_anchor and not anchor_indices(preset.env.observation, 1):
        raise InputError("the observation has no set-point error feature (e_*) to anchor the actor at", source=source,
                         key="train.actor_anchor")
    # the env's scenarios must be loadable and flyable: fail here, before training starts
    try:
        FormationVecEnv(preset.env, 1, seed=0)
    except InputError as err:
        raise InputError(err.message, source=source, key=f"env.scenarios: {err.source}".rstrip(": ")) from None
    return preset


# -- networks ---------------------------------------------------------------------------------


def anchor_indices(features: tuple[str, ...] | list[str], action_size: int) -> list[int]:
    """Observation indices of the set-point error features (``e_*``): what an anchored actor zeroes."""
    out, i = [], 0
    for name in features:
        width = action_size if name == "prev_action" else 1
        if name.startswith("e_"):
            out.extend(range(i, i + width))
        i += width
    return out


class Actor(nn.Module):
    """MLP actor: observation -> action in [-1, 1] (ReLU hidden layers, sigmoid or tanh output);
    with ``anchor_zero`` (observation indices) anchored there (:attr:`TrainConfig.actor_anchor`)."""

    def __init__(self, obs_size: int, action_size: int, hidden: tuple[int, ...], output: str,
                 anchor_zero: list[int] | None = None) -> None:
        super().__init__()
        sizes = [obs_size, *hidden, action_size]
        self.layers = nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        self.output = output
        self.anchor_zero = list(anchor_zero) if anchor_zero else None

    def _pre(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self._pre(obs)
        if self.anchor_zero:
            obs0 = obs.clone()
            obs0[..., self.anchor_zero] = 0.0
            x = x - self._pre(obs0)
        return torch.tanh(x) if self.output == "tanh" else 2.0 * torch.sigmoid(x) - 1.0

    def numpy_weights(self) -> dict[str, np.ndarray]:
        """Weights named as the policy manifest names them (actor.i.weight / actor.i.bias)."""
        out = {}
        for i, layer in enumerate(self.layers):
            out[f"actor.{i}.weight"] = layer.weight.detach().cpu().numpy().astype(np.float32)
            out[f"actor.{i}.bias"] = layer.bias.detach().cpu().numpy().astype(np.float32)
        return out


class PaperCritic(nn.Module):
    """The paper's critic: obs FC256 -> ReLU -> FC400; action FC400; added; ReLU; Q."""

    def __init__(self, obs_size: int, action_size: int) -> None:
        super().__init__()
        self.obs_fc1 = nn.Linear(obs_size, 256)
        self.obs_fc2 = nn.Linear(256, 400)
        self.action_fc = nn.Linear(action_size, 400)
        self.q = nn.Linear(400, 1)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = self.obs_fc2(torch.relu(self.obs_fc1(obs))) + self.action_fc(action)
        return self.q(torch.relu(h))


class MLPCritic(nn.Module):
    def __init__(self, obs_size: int, action_size: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        sizes = [obs_size + action_size, *hidden, 1]
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layers.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(nn.ReLU())
        self.net = nn.Sequential(*layers)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, action], dim=-1))


def make_critic(cfg: TrainConfig, obs_size: int, action_size: int) -> nn.Module:
    if cfg.critic == "paper":
        return PaperCritic(obs_size, action_size)
    return MLPCritic(obs_size, action_size, cfg.critic_hidden)


@torch.no_grad()
def polyak_update(params: list[torch.Tensor], target_params: list[torch.Tensor], tau: float) -> None:
    """target <- (1 - tau) target + tau params (in place)."""
    torch._foreach_lerp_(target_params, params, tau)


# -- replay buffer & noise --------------------------------------------------------------------


class ReplayBufferSamples(NamedTuple):
    observations: torch.Tensor
    actions: torch.Tensor
    next_observations: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor


class ReplayBuffer:
    """Preallocated ring buffer of transitions (numpy, float32)."""

    def __init__(self, size: int, obs_size: int, action_size: int) -> None:
        self.size = size
        self.obs = np.zeros((size, obs_size), np.float32)
        self.next_obs = np.zeros((size, obs_size), np.float32)
        self.actions = np.zeros((size, action_size), np.float32)
        self.rewards = np.zeros(size, np.float32)
        self.terminated = np.zeros(size, np.float32)
        self.pos = 0
        self.full = False

    def __len__(self) -> int:
        return self.size if self.full else self.pos

    def add(self, obs, next_obs, actions, rewards, terminated) -> None:
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.size
        self.obs[idx], self.next_obs[idx], self.actions[idx] = obs, next_obs, actions
        self.rewards[idx], self.terminated[idx] = rewards, terminated
        self.full = self.full or self.pos + n >= self.size
        self.pos = int((self.pos + n) % self.size)

    def sample(self, batch_size: int, rng: np.random.Generator) -> ReplayBufferSamples:
        idx = rng.integers(0, len(self), batch_size)
        return ReplayBufferSamples(
            torch.from_numpy(self.obs[idx]), torch.from_numpy(self.actions[idx]),
            torch.from_numpy(self.next_obs[idx]), torch.from_numpy(self.rewards[idx]),
            torch.from_numpy(self.terminated[idx]))

    def arrays(self) -> dict[str, np.ndarray]:
        n = len(self)
        return {"obs": self.obs[:n], "next_obs": self.next_obs[:n], "actions": self.actions[:n],
                "rewards": self.rewards[:n], "terminated": self.terminated[:n],
                "meta": np.array([self.pos, int(self.full)], dtype=np.int64)}

    def load_arrays(self, a: dict[str, np.ndarray]) -> None:
        n = len(a["obs"])
        for name in ("obs", "next_obs", "actions", "rewards", "terminated"):
            getattr(self, name)[:n] = a[name]
        self.pos, self.full = int(a["meta"][0]), bool(a["meta"][1])


class ExplorationNoise:
    """Gaussian or Ornstein-Uhlenbeck action noise (normalised units), from an injected generator."""

    def __init__(self, cfg: TrainConfig, n: int, action_size: int, rng: np.random.Generator) -> None:
        sigma = np.asarray(cfg.exploration_sigma, dtype=float)
        self.sigma = np.broadcast_to(sigma, (action_size,)) if sigma.size == 1 else sigma
        if self.sigma.shape != (action_size,):
            raise InputError(f"exploration_sigma needs 1 or {action_size} values (got {sigma.size})",
                             key="train.exploration_sigma")
        self.kind, self.theta, self.rng = cfg.exploration, cfg.ou_theta, rng
        self.state = np.zeros((n, action_size))

    def reset(self, mask: np.ndarray) -> None:
        self.state[mask] = 0.0

    def __call__(self) -> np.ndarray:
        w = self.rng.standard_normal(self.state.shape)
        if self.kind == "gaussian":
            return self.sigma * w
        self.state = self.state - self.theta * self.state + self.sigma * w
        return self.state.copy()


# -- checkpoints --------------------------------------------------------------------------------


def _optimizer_tensors(prefix: str, opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors = {}
    for idx, st in sd["state"].items():
        for key, value in st.items():
            tensors[f"{prefix}.{idx}.{key}"] = value if torch.is_tensor(value) else torch.tensor(value)
    return tensors, {"param_groups": sd["param_groups"], "keys": {str(i): list(st) for i, st in sd["state"].items()}}


def _load_optimizer(prefix: str, opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: dict) -> None:
    state = {int(i): {k: tensors[f"{prefix}.{i}.{k}"] for k in keys} for i, keys in meta["keys"].items()}
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


# -- the learner: networks, targets, optimisers and one gradient update ----------------------------


@dataclass
class Learner:
    """Algorithm 1 of DDPG (Lillicrap et al.) / TD3 (Fujimoto et al.): the actor, the critic(s),
    their target copies and the two Adam optimisers. ``qf2`` and ``qf2_target`` are TD3's twin
    critic (None in DDPG)."""

    actor: Actor
    qf1: nn.Module
    qf2: nn.Module | None
    target_actor: Actor
    qf1_target: nn.Module
    qf2_target: nn.Module | None
    q_optimizer: torch.optim.Optimizer
    actor_optimizer: torch.optim.Optimizer

    def modules(self) -> list[tuple[str, nn.Module]]:
        """The networks by the names their tensors carry in a checkpoint (the twin where there is one)."""
        named = (("actor", self.actor), ("qf1", self.qf1), ("qf2", self.qf2), ("target_actor", self.target_actor),
                 ("qf1_target", self.qf1_target), ("qf2_target", self.qf2_target))
        return [(name, module) for name, module in named if module is not None]

    def critic_parameters(self) -> list[torch.Tensor]:
        """qf1's parameters, then qf2's (the order the critics' optimiser holds them in)."""
        return _parameters(self.qf1, self.qf2)

    def critic_target_parameters(self) -> list[torch.Tensor]:
        return _parameters(self.qf1_target, self.qf2_target)


def _parameters(*modules: nn.Module | None) -> list[torch.Tensor]:
    """The parameters of the modules, in their order (None skipped)."""
    return [p for module in modules if module is not None for p in module.parameters()]


def make_learner(cfg: TrainConfig, obs_size: int, action_size: int, anchor: list[int] | None) -> Learner:
    """The networks at their initial weights (drawn from torch's generator, actor first), the
    targets as copies of them, and the optimisers."""
    actor = Actor(obs_size, action_size, cfg.actor_hidden, cfg.actor_output, anchor)
    if cfg.actor_zero_output:
        with torch.no_grad():
            actor.layers[-1].weight.zero_()
            actor.layers[-1].bias.zero_()
    qf1 = make_critic(cfg, obs_size, action_size)
    qf2 = make_critic(cfg, obs_size, action_size) if cfg.algorithm == "td3" else None
    return Learner(actor, qf1, qf2, copy.deepcopy(actor), copy.deepcopy(qf1), copy.deepcopy(qf2),
                   torch.optim.Adam(_parameters(qf1, qf2), lr=cfg.critic_lr),
                   torch.optim.Adam(actor.parameters(), lr=cfg.actor_lr))


@torch.no_grad()
def td_target(learner: Learner, cfg: TrainConfig, data: ReplayBufferSamples) -> torch.Tensor:
    """The Bellman target y = r + gamma (1 - terminated) Q'(s', a'), a' = mu'(s'); in TD3 a' carries
    clipped target-policy noise and Q' is the smaller of the twin target critics. Shape (batch,)."""
    next_actions = learner.target_actor(data.next_observations)
    if cfg.algorithm == "td3":
        smoothing = (torch.randn_like(next_actions) * cfg.target_noise).clamp(-cfg.target_noise_clip,
                                                                             cfg.target_noise_clip)
        next_actions = (next_actions + smoothing).clamp(-1.0, 1.0)
    qf_next = learner.qf1_target(data.next_observations, next_actions)
    if learner.qf2_target is not None:
        qf_next = torch.min(qf_next, learner.qf2_target(data.next_observations, next_actions))
    return data.rewards + (1.0 - data.terminated) * cfg.gamma * qf_next.view(-1)


def update_critics(learner: Learner, data: ReplayBufferSamples, next_q_value: torch.Tensor) -> None:
    """One Adam step of the critic(s) on the squared error to the Bellman target."""
    qf_loss = ((learner.qf1(data.observations, data.actions).view(-1) - next_q_value) ** 2).mean()
    if learner.qf2 is not None:
        qf_loss = qf_loss + ((learner.qf2(data.observations, data.actions).view(-1) - next_q_value) ** 2).mean()
    learner.q_optimizer.zero_grad()
    qf_loss.backward()
    learner.q_optimizer.step()


def update_actor(learner: Learner, data: ReplayBufferSamples) -> None:
    """One Adam step of the actor along dQ/da: minimise -qf1(s, mu(s))."""
    actor_loss = -learner.qf1(data.observations, learner.actor(data.observations)).mean()
    learner.actor_optimizer.zero_grad()
    actor_loss.backward()
    learner.actor_optimizer.step()


def update(learner: Learner, cfg: TrainConfig, data: ReplayBufferSamples, n_updates: int) -> None:
    """The ``n_updates``-th gradient update (counted from 1): the critics on the Bellman target;
    every ``policy_delay``-th (TD3; every one in DDPG) the actor, once past the critic's warm-up,
    and the Polyak-averaged targets."""
    update_critics(learner, data, td_target(learner, cfg, data))
    policy_delay = cfg.policy_delay if cfg.algorithm == "td3" else 1
    if n_updates % policy_delay == 0:
        if n_updates > cfg.critic_warmup_updates:  # the actor waits for a warmed-up critic
            update_actor(learner, data)
            polyak_update(list(learner.actor.parameters()), list(learner.target_actor.parameters()), cfg.tau)
        # the critic's targets track it during the warm-up too (else it regresses on a frozen, random
        # target network)
        polyak_update(learner.critic_parameters(), learner.critic_target_parameters(), cfg.tau)


# -- records of a run and the policy artefact ------------------------------------------------------


class TrainResult(NamedTuple):
    policy_dir: Path
    global_step: int
    episodes: int
    final_return: float | None
    """Mean return of the last 10 finished training episodes."""
    wall_s: float
    interrupted: bool


def _git_commit() -> str:
    """The checkout's HEAD commit, read from the files (no git process); "unknown" outside a checkout.

    A linked worktree's ``.git`` is a file naming its git directory; a branch ref not in that
    directory or the common one as a loose file is looked up in ``packed-refs``."""
    git = paths.project_root() / ".git"
    try:
        if git.is_file():  # a linked worktree: "gitdir: <dir>"
            git = Path(git.read_text().split(":", 1)[1].strip())
        common = git / "commondir"
        common_dir = (git / common.read_text().strip()).resolve() if common.is_file() else git
        ref = (git / "HEAD").read_text().strip()
        if not ref.startswith("ref: "):
            return ref
        name = ref[5:]
        for d in (git, common_dir):
            if (d / name).is_file():
                return (d / name).read_text().strip()
        for line in (common_dir / "packed-refs").read_text().splitlines():
            if line.endswith(" " + name):
                return line.split(" ", 1)[0]
    except (OSError, IndexError):
        pass
    return "unknown"


def policy_manifest(preset: Preset, env: FormationVecEnv, seed: int, step: int,
                    metrics: dict[str, Any] | None) -> dict[str, Any]:
    cfg = preset.train
    obs_size, act_size = env.observation_size, env.action_size
    if cfg is None:  # PPO: the Gaussian policy's mean, tanh(MLP)
        layers = mlp_manifest_layers("actor", [obs_size, *preset.ppo.actor_hidden, act_size], preset.ppo.activation)
        architecture: dict[str, Any] = {"layers": layers, "output": "tanh"}
    else:
        architecture = {"layers": mlp_manifest_layers("actor", [obs_size, *cfg.actor_hidden, act_size]),
                        "output": cfg.actor_output,
                        **({"anchor_zero": anchor_indices(preset.env.observation, act_size)} if cfg.actor_anchor
                           else {})}
    env_dict = to_dict(preset.env)
    if preset.env.action.base == "none":  # no base law: the manifest carries none of its fields
        for key in ("residual_scale", "base_gains"):
            env_dict["action"].pop(key)
    features = list(preset.env.observation)
    units = []
    for name in features:
        units.extend([f"action ({act_size})"] * act_size if name == "prev_action" else [FEATURES[name].unit])
    lo, hi = env.airspeed_range
    names, low, high = ["airspeed_mps", "roll_rad"], [lo, -env.roll_max_rad], [hi, env.roll_max_rad]
    if act_size == 3:
        off = preset.env.action.altitude_offset_m
        names.append("altitude_offset_m")
        low.append(-off)
        high.append(off)
    return {
        "preset": preset.name,
        "description": preset.description,
        "architecture": architecture,
        "observation": {"features": features, "units": units, "offset": [0.0] * obs_size,
                        "scale": [1.0] * obs_size},
        "action": {"names": names, "low": low, "high": high},
        "control_hz": env.control_hz,
        "env": env_dict,
        **({"train": to_dict(cfg)} if cfg is not None else {"algorithm": "ppo", "ppo": to_dict(preset.ppo)}),
        "seed": seed,
        "global_step": step,
        "git_commit": _git_commit(),
        "metrics": metrics or {},
    }


def _plot_returns(path: Path, returns: list[float], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ep = np.arange(1, len(returns) + 1)
    ax.plot(ep, returns, color="tab:blue", alpha=0.35, lw=1, label="episode reward")
    if len(returns) >= 5:
        k = min(20, len(returns))
        avg = np.convolve(returns, np.ones(k) / k, mode="valid")
        ax.plot(ep[k - 1:], avg, color="tab:blue", lw=2, label=f"average reward ({k} episodes)")
    ax.set_xlabel("episode")
    ax.set_ylabel("episode reward")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def evaluations_planned(total_steps: int, every: int) -> int:
    """Evaluations of a run: one at each multiple of ``every`` up to ``total_steps``, plus the final
    one unless ``total_steps`` is such a multiple (then that evaluation is the final one)."""
    return total_steps // every + (1 if total_steps % every else 0)


def _clock(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


# -- the training run: set up, act, store, learn, evaluate, checkpoint, export -----------------


@dataclass
class Progress:
    """The counters of a run, kept in its checkpoint."""

    global_step: int = 0
    """Env steps so far, summed over the worlds."""
    episodes: int = 0
    """Training episodes finished."""
    n_updates: int = 0
    """Gradient updates so far."""
    update_credit: float = 0.0
    """Updates earned by the env steps and not yet made (``updates_per_step`` may be a fraction)."""
    episode_returns: list[float] = field(default_factory=list)
    last_eval: dict[str, Any] | None = None
    """The latest evaluation's result."""
    wall_before: float = 0.0
    """Wall time of the run before this process (resumed) continued it, s."""


@dataclass
class _Run:
    """A training run as set up: its preset, seed and directory, the worlds, the learner, the
    replay buffer, the noise and sampler generators, and its counters."""

    preset: Preset
    seed: int
    out_dir: Path
    resumed: bool
    envs: FormationVecEnv
    learner: Learner
    rb: ReplayBuffer
    noise: ExplorationNoise
    sample_rng: np.random.Generator
    env_seed: int
    eval_seed: int
    progress: Progress = field(default_factory=Progress)

    @property
    def cfg(self) -> TrainConfig:
        return self.preset.train

    @property
    def rec_dir(self) -> Path:
        return self.out_dir / "train"

    @property
    def ckpt_dir(self) -> Path:
        return self.out_dir / "train" / "checkpoint"


def _setup(preset: Preset, out_dir: Path, seed: int, resume: bool) -> _Run:
    """Seed every generator from ``seed`` (one SeedSequence), build the worlds, the learner, the
    replay buffer and the exploration noise; with ``resume``, restore them from the checkpoint."""
    cfg = preset.train
    torch.set_num_threads(cfg.torch_threads)
    torch.use_deterministic_algorithms(True)
    env_seed, noise_seed, sample_seed, torch_seed, eval_seed = np.random.SeedSequence(seed).generate_state(5)
    torch.manual_seed(int(torch_seed))
    envs = FormationVecEnv(preset.env, cfg.n_envs, seed=int(env_seed))
    obs_size, act_size = envs.observation_size, envs.action_size
    sample_rng = np.random.default_rng(int(sample_seed))
    noise = ExplorationNoise(cfg, cfg.n_envs, act_size, np.random.default_rng(int(noise_seed)))
    anchor = anchor_indices(preset.env.observation, act_size) if cfg.actor_anchor else None  # (load_preset checked)
    learner = make_learner(cfg, obs_size, act_size, anchor)
    rb = ReplayBuffer(min(cfg.buffer_size, max(cfg.total_steps, 1)), obs_size, act_size)
    run = _Run(preset, seed, out_dir, resume, envs, learner, rb, noise, sample_rng, int(env_seed), int(eval_seed))
    if resume:
        _load_checkpoint(run)
    return run


def _load_checkpoint(run: _Run) -> None:
    """Networks, optimisers, replay buffer, counters and generator states from the run's checkpoint."""
    ckpt_dir = run.ckpt_dir
    if not (ckpt_dir / "progress.yaml").is_file():
        raise InputError("no checkpoint to resume from", source=str(ckpt_dir))
    from safetensors.torch import load_file

    prog = yaml.safe_load((ckpt_dir / "progress.yaml").read_text())
    tensors = load_file(str(ckpt_dir / "state.safetensors"))
    for name, module in run.learner.modules():
        module.load_state_dict({k[len(name) + 1:]: v for k, v in tensors.items() if k.startswith(name + ".")})
    _load_optimizer("q_optimizer", run.learner.q_optimizer, tensors, prog["q_optimizer"])
    _load_optimizer("actor_optimizer", run.learner.actor_optimizer, tensors, prog["actor_optimizer"])
    with np.load(ckpt_dir / "buffer.npz", allow_pickle=False) as z:
        run.rb.load_arrays(dict(z))
    run.progress = Progress(prog["global_step"], prog["episodes"], prog["n_updates"], prog["update_credit"],
                            list(prog["episode_returns"]), prog.get("last_eval"), prog["wall_s"])
    run.sample_rng.bit_generator.state = prog["sample_rng"]
    run.noise.rng.bit_generator.state = prog["noise_rng"]
    torch.set_rng_state(tensors["torch_rng_state"])
    run.envs.rng = np.random.default_rng([run.env_seed, run.progress.global_step])


def _save_checkpoint(run: _Run, wall_s: float) -> None:
    """Write the checkpoint :func:`_load_checkpoint` reads, atomically (the old one stays until the new is whole)."""
    from safetensors.torch import save_file

    learner, progress = run.learner, run.progress

    def write(tmp: Path) -> None:
        tensors: dict[str, torch.Tensor] = {}
        for name, module in learner.modules():
            tensors.update({f"{name}.{k}": v.contiguous() for k, v in module.state_dict().items()})
        q_t, q_meta = _optimizer_tensors("q_optimizer", learner.q_optimizer)
        a_t, a_meta = _optimizer_tensors("actor_optimizer", learner.actor_optimizer)
        tensors.update(q_t)
        tensors.update(a_t)
        tensors["torch_rng_state"] = torch.get_rng_state()
        save_file(tensors, str(tmp / "state.safetensors"))
        np.savez(tmp / "buffer.npz", **run.rb.arrays())
        (tmp / "progress.yaml").write_text(yaml.safe_dump({
            "global_step": progress.global_step, "episodes": progress.episodes, "n_updates": progress.n_updates,
            "update_credit": progress.update_credit, "wall_s": wall_s,
            "episode_returns": [float(x) for x in progress.episode_returns],
            "sample_rng": run.sample_rng.bit_generator.state, "noise_rng": run.noise.rng.bit_generator.state,
            "q_optimizer": q_meta, "actor_optimizer": a_meta, "last_eval": progress.last_eval,
        }, sort_keys=False))

    write_directory_atomically(run.ckpt_dir, write)


def _export_policy(run: _Run, metrics: dict[str, Any] | None) -> None:
    """The actor as the policy artefact in the run's directory."""
    manifest = policy_manifest(run.preset, run.envs, run.seed, run.progress.global_step, metrics)
    save_policy_keep_records(run.out_dir, manifest, run.learner.actor.numpy_weights())


def explore(actor: Actor, noise: ExplorationNoise, obs: np.ndarray, uniform: bool) -> np.ndarray:
    """The actions of one step, (n_envs, action_size) in [-1, 1]: the actor's plus exploration
    noise, or (``uniform``, the first ``random_steps``) uniformly random."""
    if uniform:
        return noise.rng.uniform(-1.0, 1.0, noise.state.shape)
    with torch.no_grad():
        actions = actor(torch.from_numpy(obs)).numpy().astype(np.float64)
    return np.clip(actions + noise(), -1.0, 1.0)


def store(rb: ReplayBuffer, obs: np.ndarray, actions: np.ndarray, next_obs: np.ndarray, rewards: np.ndarray,
          terminated: np.ndarray, truncated: np.ndarray, info: dict[str, Any]) -> np.ndarray:
    """Store one step's transitions; returns which worlds' episodes it ended.

    A world that ended was reset by the env: its transition's next observation is its final one
    (``info["final_observation"]``). Only ``terminated`` is stored, so a time-limit truncation bootstraps."""
    done = terminated | truncated
    real_next_obs = next_obs.copy()
    if done.any():
        real_next_obs[done] = info["final_observation"][done]
    rb.add(obs, real_next_obs, actions, rewards, terminated)
    return done


class _EpisodesInFlight:
    """The return and length so far of each world's episode."""

    def __init__(self, n: int) -> None:
        self.returns = np.zeros(n)
        self.lengths = np.zeros(n, dtype=np.int64)

    def step(self, rewards: np.ndarray, done: np.ndarray) -> list[tuple[np.float64, int]]:
        """Count one step; the (return, length) of the episodes it ended, which start again from 0."""
        self.returns += rewards
        self.lengths += 1
        ended = [(self.returns[i], int(self.lengths[i])) for i in np.nonzero(done)[0]]
        self.returns[done] = 0.0
        self.lengths[done] = 0
        return ended


def learn(run: _Run) -> None:
    """The gradient updates one env step of the worlds earns (``updates_per_step`` each; a fraction
    carries over), each on a fresh batch from the replay buffer."""
    cfg, progress = run.cfg, run.progress
    progress.update_credit += cfg.updates_per_step * cfg.n_envs
    while progress.update_credit >= 1.0:
        progress.update_credit -= 1.0
        data = run.rb.sample(cfg.batch_size, run.sample_rng)
        progress.n_updates += 1
        update(run.learner, cfg, data, progress.n_updates)


class _Records:
    """What a run shows and keeps as it goes: ``metrics.csv``, TensorBoard (when installed), the
    progress bar and its ETA, and the run's wall time."""

    HEADER = ["global_step", "episode", "episode_return", "episode_length", "eval_return", "eval_success_rate",
              "eval_range_rms_m", "eval_azimuth_rms_deg", "wall_s"]

    def __init__(self, run: _Run, progress: bool, log) -> None:
        cfg = run.cfg
        run.rec_dir.mkdir(parents=True, exist_ok=True)
        csv_path = run.rec_dir / "metrics.csv"
        csv_new = not csv_path.exists() or not run.resumed
        self.csv_file = open(csv_path, "w" if csv_new else "a", newline="")
        self.writer = csv.writer(self.csv_file)
        if csv_new:
            self.writer.writerow(self.HEADER)
        self.tb = _tensorboard(run.rec_dir / "tensorboard")
        from tqdm import tqdm

        interactive = hasattr(log, "isatty") and log.isatty()
        # On a terminal the bar redraws in place; in a log file it writes a line every 30 s.
        self.refresh_s = 0.5 if interactive else 30.0
        # tqdm's own remaining time is left out: it knows nothing of the evaluations (the postfix's eta does)
        self.bar = tqdm(total=cfg.total_steps, initial=run.progress.global_step, unit="step", file=log,
                        disable=not progress, dynamic_ncols=interactive, ncols=None if interactive else 130,
                        mininterval=self.refresh_s, desc=f"train {run.preset.name}",
                        bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]")
        self.cfg = cfg
        self.wall_before = run.progress.wall_before
        self.steps_at_start = run.progress.global_step
        self.eval_wall_s: list[float] = []
        """Wall time of each evaluation so far (the ETA counts the evaluations still to run)."""
        # env steps (calls, each of eval_episodes worlds) of one evaluation: its duration before one is measured
        self.eval_env_steps = len(run.preset.env.scenarios) * (run.preset.env.episode_steps
                                                               or int(run.envs.episode_steps.max()))
        self.t_start = time.perf_counter()

    def wall_s(self) -> float:
        """Wall time of the run so far (a resumed run's earlier processes included), s."""
        return self.wall_before + time.perf_counter() - self.t_start

    def episode(self, progress: Progress, episode_return: np.float64, length: int) -> None:
        self.writer.writerow([progress.global_step, progress.episodes, f"{episode_return:.6g}", length, "", "", "", "",
                              f"{self.wall_s():.2f}"])
        if self.tb is not None:
            self.tb.add_scalar("train/episode_return", episode_return, progress.global_step)

    def evaluation(self, progress: Progress) -> None:
        result = progress.last_eval
        overall = result["overall"]
        self.writer.writerow([progress.global_step, progress.episodes, "", "", f"{result['mean_return']:.6g}",
                              overall["success_rate"], overall["range_rms_m"], overall["azimuth_rms_deg"],
                              f"{self.wall_s():.2f}"])
        self.csv_file.flush()
        if self.tb is not None:
            self.tb.add_scalar("eval/return", result["mean_return"], progress.global_step)

    def eta_s(self, global_step: int, eval_done: float = 0.0, eval_elapsed_s: float = 0.0) -> float | None:
        """Seconds to the end of the run: the training steps left at the measured rate, plus the
        evaluations left (``eval_done`` of the one running) at their measured duration; before the
        first is measured, at the training's env-step rate (an overestimate: no updates in an evaluation)."""
        cfg = self.cfg
        train_s = time.perf_counter() - self.t_start - sum(self.eval_wall_s) - eval_elapsed_s
        if global_step <= self.steps_at_start or train_s <= 0:
            return None
        rate = (global_step - self.steps_at_start) / train_s
        per_eval = float(np.mean(self.eval_wall_s)) if self.eval_wall_s else self.eval_env_steps * cfg.n_envs / rate
        done = self.steps_at_start // cfg.eval_every_steps + len(self.eval_wall_s) + eval_done  # (a resumed run's)
        left = max(evaluations_planned(cfg.total_steps, cfg.eval_every_steps) - done, 0.0)
        return max(cfg.total_steps - global_step, 0) / rate + left * per_eval

    def show(self, progress: Progress) -> None:
        """Every 50 steps of the worlds: steps/s, recent return, the last evaluation and the ETA on the bar."""
        if progress.global_step % (50 * self.cfg.n_envs) >= self.cfg.n_envs:
            return
        elapsed = time.perf_counter() - self.t_start
        sps = (progress.global_step - self.steps_at_start) / elapsed if elapsed > 0 else 0.0
        post = {"sps": f"{sps:.0f}"}
        if progress.episode_returns:
            post["ret"] = f"{np.mean(progress.episode_returns[-10:]):.1f}"
        if progress.last_eval:
            post["eval"] = f"{progress.last_eval['mean_return']:.1f}"
            post["ok"] = f"{progress.last_eval['overall']['success_rate']:.0%}"
        eta = self.eta_s(progress.global_step)
        if eta is not None:
            post["eta"] = _clock(eta)
        self.bar.set_postfix(post, refresh=False)

    def evaluate(self, run: _Run, stop: StopRequest) -> dict[str, Any]:
        """Evaluate the actor as the policy it exports (eval's episodes), showing how far it is on the bar."""
        step = run.progress.global_step
        policy = Policy(policy_manifest(run.preset, run.envs, run.seed, step, None), run.learner.actor.numpy_weights())
        t0 = time.perf_counter()
        shown = [t0 - self.refresh_s]  # the first call shows at once

        def show(fraction: float) -> None:
            if stop.requested:  # Ctrl-C/SIGTERM also stops an evaluation
                raise KeyboardInterrupt
            now = time.perf_counter()
            if now - shown[0] >= self.refresh_s:
                shown[0] = now
                eta = self.eta_s(step, fraction, now - t0)
                self.bar.set_postfix_str(f"evaluating {fraction:.0%}" + (f", eta {_clock(eta)}" if eta else ""))

        show(0.0)
        result = evaluate_controller(policy.act, run.preset.env, episodes=run.cfg.eval_episodes, seed=run.eval_seed,
                                     episode_steps=run.preset.env.episode_steps, progress=show)
        self.eval_wall_s.append(time.perf_counter() - t0)
        self.bar.set_postfix_str(f"evaluated in {self.eval_wall_s[-1]:.0f} s: return {result['mean_return']:.1f}, "
                                 f"success {result['overall']['success_rate']:.0%}", refresh=False)
        return result

    def close(self) -> None:
        self.csv_file.close()
        if self.tb is not None:
            self.tb.close()


def _tensorboard(log_dir: Path):
    """A TensorBoard writer, or None when tensorboard is not installed (the CSV is the record)."""
    try:
        from torch.utils.tensorboard import SummaryWriter

        return SummaryWriter(str(log_dir))
    except Exception:
        return None


def _run_loop(run: _Run, records: _Records, stop: StopRequest) -> None:
    """Act, store and learn to ``total_steps``; evaluate every ``eval_every_steps`` and at the end,
    checkpoint and export every ``checkpoint_every_steps``. Raises KeyboardInterrupt when asked to stop."""
    cfg, progress = run.cfg, run.progress
    in_flight = _EpisodesInFlight(cfg.n_envs)
    obs, _ = run.envs.reset()
    next_eval = (progress.global_step // cfg.eval_every_steps + 1) * cfg.eval_every_steps
    next_ckpt = (progress.global_step // cfg.checkpoint_every_steps + 1) * cfg.checkpoint_every_steps
    last_eval_step = None
    while progress.global_step < cfg.total_steps:
        if stop.requested:
            raise KeyboardInterrupt
        actions = explore(run.learner.actor, run.noise, obs, progress.global_step < cfg.random_steps)
        next_obs, rewards, terminated, truncated, info = run.envs.step(actions)
        done = store(run.rb, obs, actions, next_obs, rewards, terminated, truncated, info)
        obs = next_obs
        progress.global_step += cfg.n_envs
        records.bar.update(cfg.n_envs)
        for episode_return, length in in_flight.step(rewards, done):
            progress.episodes += 1
            progress.episode_returns.append(float(episode_return))
            records.episode(progress, episode_return, length)
        run.noise.reset(done)
        if progress.global_step >= cfg.learning_starts and len(run.rb) >= cfg.batch_size:
            learn(run)
        if progress.global_step >= next_eval:
            next_eval += cfg.eval_every_steps
            progress.last_eval, last_eval_step = records.evaluate(run, stop), progress.global_step
            records.evaluation(progress)
        if progress.global_step >= next_ckpt:
            next_ckpt += cfg.checkpoint_every_steps
            _save_checkpoint(run, records.wall_s())
            _export_policy(run, progress.last_eval)
            _plot_returns(run.rec_dir / "returns.png", progress.episode_returns, f"{run.preset.name}: episode reward")
        records.show(progress)
    if last_eval_step != progress.global_step:  # the final evaluation, unless the last one was at this step
        progress.last_eval = records.evaluate(run, stop)


def _finish(run: _Run, records: _Records, interrupted: bool) -> TrainResult:
    """The last checkpoint, the policy (with the final evaluation unless interrupted) and the return plot."""
    progress = run.progress
    wall = records.wall_s()
    final_metrics = None if interrupted else progress.last_eval
    _save_checkpoint(run, records.wall_s())
    _export_policy(run, _summary_metrics(final_metrics, progress.episode_returns, wall))
    _plot_returns(run.rec_dir / "returns.png", progress.episode_returns, f"{run.preset.name}: episode reward")
    records.close()
    returns = progress.episode_returns
    final_return = float(np.mean(returns[-10:])) if returns else None
    return TrainResult(run.out_dir, progress.global_step, progress.episodes, final_return, wall, interrupted)


def train(preset: Preset, out_dir: str | Path, seed: int = 0, *, resume: bool = False,
          progress: bool = True, log=sys.stderr) -> TrainResult:
    """Train ``preset`` into the policy directory ``out_dir`` (its training records in out_dir/train).

    ``resume``: continue from out_dir/train/checkpoint (networks, optimisers, replay buffer,
    counters and generator states). Episodes in flight at the checkpoint restart, so a resumed
    run is not bit-identical to an uninterrupted one; an uninterrupted run is bit-identical
    to another with the same seed (on CPU, same torch_threads).
    """
    if preset.ppo is not None:
        from formation_bridge.learning.ppo import train_ppo

        return train_ppo(preset, out_dir, seed, resume=resume, progress=progress, log=log)
    run = _setup(preset, Path(out_dir), seed, resume)
    records = _Records(run, progress, log)
    stop = StopRequest().install()  # Ctrl-C/SIGTERM: stop between two steps
    interrupted = False
    try:
        _run_loop(run, records, stop)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        records.bar.close()
        stop.restore()
    return _finish(run, records, interrupted)


def _summary_metrics(eval_result: dict[str, Any] | None, returns: list[float], wall_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {"train_wall_s": round(wall_s, 1), "train_episodes": len(returns),
                           "final_episode_return": returns[-1] if returns else None,
                           "mean_return_last_10": float(np.mean(returns[-10:])) if returns else None}
    if eval_result:
        out["eval"] = eval_result
    return out


def save_policy_keep_records(out_dir: Path, manifest: dict[str, Any], weights: dict[str, np.ndarray]) -> None:
    """Write the policy files into out_dir next to its train/ records (atomically per file pair).

    save_policy replaces a whole directory; here the directory also holds train/, so the two
    files are written to a fresh temp policy dir and moved in one by one.
    """
    tmp = out_dir.parent / f".{out_dir.name}.policy-{os.getpid()}"
    save_policy(tmp, manifest, weights)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name in ("policy.safetensors", "policy.yaml"):
        os.replace(tmp / name, out_dir / name)
    shutil.rmtree(tmp, ignore_errors=True)
