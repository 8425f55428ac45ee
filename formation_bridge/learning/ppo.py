"""PPO from scratch over batched kinematic worlds (Schulman et al. 2017), CleanRL-style.

:func:`train_ppo` reads top to bottom like CleanRL's ``ppo_continuous_action.py``: roll the
Gaussian policy out for ``num_steps`` in ``n_envs`` worlds at once, compute advantages with
GAE(gamma, gae_lambda), then ``update_epochs`` passes of minibatch updates of the clipped
surrogate objective, the value regression and an entropy bonus. Names follow the paper and
CleanRL: ``agent``, ``logprobs``, ``advantages``, ``returns``, ``clip_coef``, ``vf_coef``.

No guidance law enters the action path, the loss or the data: the actor maps the observation
to the setpoints and the rewards come from the simulator's truth (``EnvConfig.reward``).

- The policy is ``N(mu(o), diag(exp(log_std)))`` with ``mu = tanh(MLP(o))`` in [-1, 1] and a
  state-independent ``log_std``; the env clips a sampled action to [-1, 1] and scales it per
  dimension at its edge. The exported policy is the mean, ``tanh(MLP(o))``: the manifest's
  ``output: tanh``, so numpy inference (:class:`~formation_bridge.control.policy.Policy`) flies it as is.
- Observations are the named features of :mod:`formation_bridge.control.observations`, each already
  normalised by a known bound (the manifest's offset/scale stay 0/1); advantages are
  normalised per minibatch.
- Time-limit truncation bootstraps: a truncated step's reward gets ``gamma * V(final
  observation)`` and the GAE chain stops there; only ``terminated`` (collision, lost leader)
  leaves the next value out.
- A curriculum (:class:`CurriculumStage`) changes the scenarios and the start range of new
  episodes over training; each new episode draws the follower's autopilot response
  (:class:`ResponseRandomisation`) in the kinematic world.
- The worlds' first episodes have random lengths (up to ``episode_steps``), so their time limits
  spread over the iterations instead of all falling in one.
- One seed reaches every generator: the env's, the episode draws' (first lengths, responses), the
  minibatch shuffle's (numpy, from one SeedSequence) and torch's (network init, action noise).
  With ``torch.use_deterministic_algorithms`` two runs with the same seed and ``torch_threads``
  give bit-identical weights on CPU.
"""

from __future__ import annotations

import csv
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from formation_bridge.config import Interval, require
from formation_bridge.learning.interrupts import StopRequest


@dataclass(frozen=True)
class CurriculumStage:
    """What new episodes fly until a fraction of training has passed."""

    until_fraction: float
    """The stage lasts until this fraction of ``total_steps`` (the last stage: 1)."""
    scenarios: tuple[str, ...]
    """Scenario names or files drawn uniformly per episode ("random": a new random manoeuvre)."""
    start_range_m: Interval | None = None
    """Initial range of the follower from the leader, m; None: each scenario's own (60-150 m)."""

    def __post_init__(self) -> None:
        require(0 < self.until_fraction <= 1, "until_fraction", f"must be in (0, 1] (got {self.until_fraction})")
        require(len(self.scenarios) > 0, "scenarios", "needs at least one scenario")


@dataclass(frozen=True)
class ResponseRandomisation:
    """Per-episode draws of the follower's closed-loop autopilot response (kinematic world)."""

    roll_tau_s: Interval = Interval(0.35, 0.35)
    """Roll-angle time constant, s."""
    roll_rate_max_deg_s: Interval = Interval(60.0, 60.0)
    """Roll-rate limit, deg/s."""
    airspeed_tau_s: Interval = Interval(2.0, 2.0)
    """Airspeed time constant, s."""
    accel_max_mps2: Interval = Interval(2.0, 2.0)
    """Airspeed slew limit speeding up, m/s^2."""
    decel_max_mps2: Interval | None = None
    """Airspeed slew limit slowing down, m/s^2, drawn on its own; None: the speeding-up draw (symmetric)."""

    def __post_init__(self) -> None:
        for name in ("roll_tau_s", "roll_rate_max_deg_s", "airspeed_tau_s", "accel_max_mps2"):
            require(getattr(self, name).lo > 0, name, "must be > 0")
        require(self.decel_max_mps2 is None or self.decel_max_mps2.lo > 0, "decel_max_mps2", "must be > 0")


@dataclass(frozen=True)
class PPOConfig:
    """Every hyper-parameter of a PPO run (the preset file gives a reason for each value)."""

    actor_hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the actor's mean MLP (``activation`` between; tanh output)."""
    critic_hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the value MLP (``activation`` between)."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Hidden-layer activation of both networks."""
    log_std_init: float = -0.5
    """Initial log standard deviation of the Gaussian policy, normalised action units."""
    learning_rate: float = 3e-4
    """Adam step size of actor and critic (one optimiser)."""
    anneal_lr: bool = True
    """Decay the step size linearly to 0 over training."""
    total_steps: int = 10_000_000
    """Environment steps, summed over the batched worlds."""
    n_envs: int = 1024
    """Worlds stepped together."""
    num_steps: int = 32
    """Steps per world per rollout (a rollout is ``n_envs * num_steps`` transitions)."""
    gamma: float = 0.99
    """Discount per control step."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    num_minibatches: int = 4
    """Minibatches per epoch."""
    update_epochs: int = 5
    """Passes over each rollout."""
    clip_coef: float = 0.2
    """Clipping of the probability ratio in the surrogate objective."""
    ent_coef: float = 0.0
    """Weight of the entropy bonus."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip, of the actor's and of the critic's gradients apart."""
    target_kl: float | None = None
    """Stop an update's epochs early once the approximate KL exceeds this; None: never."""
    reward_scale: float = 0.1
    """Rewards are multiplied by this before learning (keeps the values O(10))."""
    curriculum: tuple[CurriculumStage, ...] = ()
    """Stages in order; empty: the env's scenarios and start range throughout."""
    response: ResponseRandomisation | None = None
    """Per-episode autopilot response draws; None: the airframe's nominal response."""
    eval_every_iterations: int = 50
    """Iterations between evaluations of the mean policy (numpy, the exported artefact)."""
    eval_scenarios: tuple[str, ...] = ("circle_paper", "figure8")
    """Scenarios of those evaluations (kinematic world, each scenario's own starts)."""
    eval_episodes: int = 8
    """Episodes per evaluation scenario."""
    eval_episode_steps: int | None = 2400
    """Length of an evaluation episode; None: the scenario's duration."""
    torch_threads: int = 1
    """torch's intra-op threads (part of what makes a run bit-reproducible)."""

    def __post_init__(self) -> None:
        for name in ("learning_rate", "gamma", "gae_lambda", "clip_coef", "vf_coef", "max_grad_norm", "reward_scale"):
            require(getattr(self, name) > 0, name, f"must be > 0 (got {getattr(self, name)})")
        require(self.gamma < 1 and self.gae_lambda <= 1, "gamma", "gamma < 1 and gae_lambda <= 1")
        for name in ("total_steps", "n_envs", "num_steps", "num_minibatches", "update_epochs",
                     "eval_every_iterations", "eval_episodes", "torch_threads"):
            require(getattr(self, name) >= 1, name, f"must be >= 1 (got {getattr(self, name)})")
        require((self.n_envs * self.num_steps) % self.num_minibatches == 0, "num_minibatches",
                "must divide n_envs * num_steps")
        require(self.ent_coef >= 0, "ent_coef", "must be >= 0")
        require(all(h >= 1 for h in self.actor_hidden + self.critic_hidden) and self.actor_hidden and
                self.critic_hidden, "actor_hidden", "needs positive widths")
        fractions = [s.until_fraction for s in self.curriculum]
        require(fractions == sorted(fractions) and (not fractions or fractions[-1] == 1.0), "curriculum",
                "stages in order of until_fraction, the last at 1")

    @property
    def batch_size(self) -> int:
        return self.n_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_iterations(self) -> int:
        return max(1, self.total_steps // self.batch_size)


def curriculum_stage(cfg: PPOConfig, fraction: float) -> CurriculumStage | None:
    """The stage for a fraction of training done (None: no curriculum)."""
    for stage in cfg.curriculum:
        if fraction < stage.until_fraction:
            return stage
    return cfg.curriculum[-1] if cfg.curriculum else None


def randomise_response(params: Any, mask: np.ndarray, r: ResponseRandomisation, dt_s: float,
                       rng: np.random.Generator) -> None:
    """Draw a new follower response for the worlds in ``mask`` into the kinematic world's
    :class:`~formation_bridge.sim.kinematic.Params` (arrays (2, N), in place; column 1 the follower)."""
    from formation_bridge.sim.kinematic import FOLLOWER

    m = int(mask.sum())
    if m == 0:
        return
    params.roll_alpha[FOLLOWER, mask] = -np.expm1(-dt_s / r.roll_tau_s.sample(rng, m))
    params.roll_step_max[FOLLOWER, mask] = np.radians(r.roll_rate_max_deg_s.sample(rng, m)) * dt_s
    params.airspeed_alpha[FOLLOWER, mask] = -np.expm1(-dt_s / r.airspeed_tau_s.sample(rng, m))
    params.airspeed_step_max[FOLLOWER, mask] = r.accel_max_mps2.sample(rng, m) * dt_s
    params.airspeed_step_down_max[FOLLOWER, mask] = (params.airspeed_step_max[FOLLOWER, mask]
                                                     if r.decel_max_mps2 is None
                                                     else r.decel_max_mps2.sample(rng, m) * dt_s)


class Rollout(NamedTuple):
    """One rollout, tensors (num_steps, n_envs, ...)."""

    obs: Any
    actions: Any
    logprobs: Any
    rewards: Any
    dones: Any
    values: Any


def make_agent(obs_size: int, action_size: int, cfg: PPOConfig):
    """The actor-critic (torch): ``actor_mean``, ``actor_logstd``, ``critic``; orthogonal initialisation,
    the mean's last layer scaled by 0.01 (CleanRL's ``layer_init``: the policy starts near 0)."""
    import torch
    from torch import nn

    def mlp(sizes: list[int], out_gain: float) -> nn.Sequential:
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            layer = nn.Linear(a, b)
            last = i == len(sizes) - 2
            nn.init.orthogonal_(layer.weight, out_gain if last else math.sqrt(2.0))  # CleanRL's layer_init
            nn.init.zeros_(layer.bias)
            layers.append(layer)
            if not last:
                layers.append(nn.Tanh() if cfg.activation == "tanh" else nn.ReLU())
        return nn.Sequential(*layers)

    class Agent(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.actor_mean = mlp([obs_size, *cfg.actor_hidden, action_size], 0.01)
            self.actor_logstd = nn.Parameter(torch.full((1, action_size), float(cfg.log_std_init)))
            self.critic = mlp([obs_size, *cfg.critic_hidden, 1], 1.0)

        def get_value(self, x: torch.Tensor) -> torch.Tensor:
            return self.critic(x).view(-1)

        def mean(self, x: torch.Tensor) -> torch.Tensor:
            return torch.tanh(self.actor_mean(x))

        def get_action_and_value(self, x: torch.Tensor, action: torch.Tensor | None = None,
                                 generator: torch.Generator | None = None):
            mean = self.mean(x)
            std = torch.exp(self.actor_logstd.expand_as(mean))
            if action is None:
                action = mean + std * torch.randn(mean.shape, generator=generator)
            probs = torch.distributions.Normal(mean, std)
            return action, probs.log_prob(action).sum(-1), probs.entropy().sum(-1), self.get_value(x)

        def numpy_weights(self) -> dict[str, np.ndarray]:
            """The mean network's weights as the manifest names them (actor.i.weight / .bias)."""
            linear = [m for m in self.actor_mean if isinstance(m, nn.Linear)]
            out = {}
            for i, layer in enumerate(linear):
                out[f"actor.{i}.weight"] = layer.weight.detach().numpy().astype(np.float32)
                out[f"actor.{i}.bias"] = layer.bias.detach().numpy().astype(np.float32)
            return out

    return Agent()


def _plot_curves(path: Path, iteration_rows: list[tuple], eval_rows: list[tuple], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    if iteration_rows:
        steps, returns = zip(*[(r[0], r[1]) for r in iteration_rows if r[1] is not None], strict=True) or ((), ())
        ax1.plot(steps, returns, color="tab:blue")
    ax1.set_xlabel("environment steps")
    ax1.set_ylabel("mean episode return (finished episodes)")
    ax1.set_title(f"{title}: return")
    ax1.grid(alpha=0.3)
    if eval_rows:
        steps = [r[0] for r in eval_rows]
        ax2.plot(steps, [r[2] for r in eval_rows], "o-", color="tab:red", label="range RMS, m")
        ax2.plot(steps, [r[3] for r in eval_rows], "s-", color="tab:green", label="azimuth RMS, deg")
        ax2.set_yscale("log")
        ax3 = ax2.twinx()
        ax3.plot(steps, [100 * r[1] for r in eval_rows], "^--", color="k", label="success, %")
        ax3.set_ylim(-5, 105)
        ax3.set_ylabel("success, %")
        ax2.legend(loc="upper right")
    ax2.set_xlabel("environment steps")
    ax2.set_ylabel("steady-state RMS (evaluation, mean policy)")
    ax2.set_title(f"{title}: evaluation")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def train_ppo(preset: Any, out_dir: str | Path, seed: int = 0, *, resume: bool = False, progress: bool = True,
              log=sys.stderr):
    """Train ``preset`` (a :class:`~formation_bridge.learning.trainer.Preset` with ``ppo``) into ``out_dir``.

    Writes the policy (``policy.safetensors`` + ``policy.yaml``) and ``train/``: ``metrics.csv``
    (one row per iteration, one per evaluation), ``returns.png`` (return and evaluation curves),
    ``eval.csv`` (the evaluation curve). Ctrl-C / SIGTERM stops between two iterations and
    exports the policy as it is (interrupted). Returns a :class:`~formation_bridge.learning.trainer.TrainResult`.
    """
    import torch

    from formation_bridge.control.policy import Policy
    from formation_bridge.errors import InputError
    from formation_bridge.learning.env import FormationVecEnv
    from formation_bridge.learning.evaluate import evaluate_controller
    from formation_bridge.learning.trainer import TrainResult, policy_manifest, save_policy_keep_records

    if resume:
        raise InputError("a PPO run does not resume (it trains in minutes): start it again with the same seed",
                         source=str(out_dir))
    cfg: PPOConfig = preset.ppo
    out_dir = Path(out_dir)
    rec_dir = out_dir / "train"
    rec_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.torch_threads)
    torch.use_deterministic_algorithms(True)
    env_seed, episode_seed, shuffle_seed, torch_seed, eval_seed = np.random.SeedSequence(seed).generate_state(5)
    torch.manual_seed(int(torch_seed))
    generator = torch.Generator().manual_seed(int(torch_seed))
    episode_rng = np.random.default_rng(int(episode_seed))
    shuffle_rng = np.random.default_rng(int(shuffle_seed))

    # the env loads every scenario of every stage; a stage then names which ones new episodes draw
    all_scenarios = tuple(dict.fromkeys([*preset.env.scenarios, *(n for s in cfg.curriculum for n in s.scenarios)]))
    envs = FormationVecEnv(replace(preset.env, scenarios=all_scenarios), cfg.n_envs, seed=int(env_seed))
    if cfg.response is not None and not hasattr(envs.world, "params"):
        raise InputError("response randomisation needs the kinematic world", key="ppo.response")

    def apply_stage(stage: CurriculumStage | None) -> None:
        if stage is None:
            envs.config = replace(envs.config, scenarios=preset.env.scenarios)
        else:
            envs.config = replace(envs.config, scenarios=stage.scenarios, start_range_m=stage.start_range_m)

    obs_size, act_size = envs.observation_size, envs.action_size
    agent = make_agent(obs_size, act_size, cfg)
    optimizer = torch.optim.Adam(agent.parameters(), lr=cfg.learning_rate, eps=1e-5)
    actor_params = [*agent.actor_mean.parameters(), agent.actor_logstd]

    def manifest(step: int, metrics: dict[str, Any] | None) -> dict[str, Any]:
        return policy_manifest(preset, envs, seed, step, metrics)

    def evaluate() -> dict[str, Any]:
        policy = Policy(manifest(global_step, None), agent.numpy_weights())
        return evaluate_controller(policy.act, preset.env, scenarios=cfg.eval_scenarios, episodes=cfg.eval_episodes,
                                   seed=int(eval_seed), episode_steps=cfg.eval_episode_steps)

    csv_file = open(rec_dir / "metrics.csv", "w", newline="")
    writer = csv.writer(csv_file)
    writer.writerow(["iteration", "global_step", "episodes", "mean_episode_return", "mean_episode_length",
                     "stage", "learning_rate", "std_airspeed", "std_roll", "approx_kl", "clipfrac", "v_loss",
                     "eval_success_rate", "eval_range_rms_m", "eval_azimuth_rms_deg", "eval_elevation_rms_deg",
                     "wall_s"])
    iteration_rows: list[tuple] = []
    eval_rows: list[tuple] = []

    stop = StopRequest().install()  # Ctrl-C/SIGTERM: stop between two steps

    from tqdm import tqdm

    bar = tqdm(total=cfg.num_iterations * cfg.batch_size, unit="step", file=log, disable=not progress,
               mininterval=0.5 if (hasattr(log, "isatty") and log.isatty()) else 30.0, desc=f"train {preset.name}")

    # Storage of one rollout (CleanRL's buffers), float32
    T, N = cfg.num_steps, cfg.n_envs
    b_obs = torch.zeros((T, N, obs_size))
    b_actions = torch.zeros((T, N, act_size))
    b_logprobs, b_rewards = torch.zeros((T, N)), torch.zeros((T, N))
    b_dones, b_values = torch.zeros((T, N)), torch.zeros((T, N))

    t_start = time.perf_counter()
    global_step, episodes, interrupted = 0, 0, False
    last_eval: dict[str, Any] | None = None
    ep_return, ep_length = np.zeros(N), np.zeros(N, dtype=np.int64)
    stage = curriculum_stage(cfg, 0.0)
    apply_stage(stage)
    next_obs_np, _ = envs.reset()
    # first episodes of random lengths, so the worlds' time limits do not all fall in one iteration
    envs.steps[:] = episode_rng.integers(0, envs.episode_steps)
    if cfg.response is not None:
        randomise_response(envs.world.params, np.ones(N, dtype=bool), cfg.response, envs.dt_s, episode_rng)
    next_obs = torch.from_numpy(next_obs_np)
    try:
        for iteration in range(1, cfg.num_iterations + 1):
            if stop.requested:
                raise KeyboardInterrupt
            fraction = (iteration - 1) / cfg.num_iterations
            new_stage = curriculum_stage(cfg, fraction)
            if new_stage is not stage:
                stage = new_stage
                apply_stage(stage)
            lr_now = cfg.learning_rate * (1.0 - fraction if cfg.anneal_lr else 1.0)
            optimizer.param_groups[0]["lr"] = lr_now

            # -- rollout: the Gaussian policy in N worlds for T steps -----------------------------
            finished_returns, finished_lengths = [], []
            for step in range(T):
                b_obs[step] = next_obs
                with torch.no_grad():
                    action, logprob, _, value = agent.get_action_and_value(next_obs, generator=generator)
                b_actions[step], b_logprobs[step], b_values[step] = action, logprob, value
                obs_np, reward, terminated, truncated, info = envs.step(np.clip(action.numpy(), -1.0, 1.0))
                global_step += N
                ep_return += reward
                ep_length += 1
                done = terminated | truncated
                learn_reward = cfg.reward_scale * reward
                if truncated.any():  # a time limit, not an end: bootstrap from the last observation
                    final_obs = torch.from_numpy(info["final_observation"][truncated])
                    with torch.no_grad():
                        learn_reward[truncated] += cfg.gamma * agent.get_value(final_obs).numpy()
                if done.any():
                    finished_returns.extend(ep_return[done].tolist())
                    finished_lengths.extend(ep_length[done].tolist())
                    episodes += int(done.sum())
                    ep_return[done], ep_length[done] = 0.0, 0
                    if cfg.response is not None:
                        randomise_response(envs.world.params, done, cfg.response, envs.dt_s, episode_rng)
                b_rewards[step] = torch.from_numpy(learn_reward.astype(np.float32))
                b_dones[step] = torch.from_numpy(done.astype(np.float32))
                next_obs = torch.from_numpy(obs_np)

            # -- GAE(gamma, lambda): advantages and value targets -------------------------------------
            with torch.no_grad():
                next_value = agent.get_value(next_obs)
                advantages = torch.zeros_like(b_rewards)
                lastgaelam = torch.zeros(N)
                for t in reversed(range(T)):
                    nextvalues = next_value if t == T - 1 else b_values[t + 1]
                    nextnonterminal = 1.0 - b_dones[t]  # a done step's next observation is a new episode's
                    delta = b_rewards[t] + cfg.gamma * nextvalues * nextnonterminal - b_values[t]
                    lastgaelam = delta + cfg.gamma * cfg.gae_lambda * nextnonterminal * lastgaelam
                    advantages[t] = lastgaelam
                returns = advantages + b_values

            # -- optimise the clipped surrogate, the value loss and the entropy bonus -----------------
            obs_f, actions_f = b_obs.reshape(-1, obs_size), b_actions.reshape(-1, act_size)
            logprobs_f, advantages_f = b_logprobs.reshape(-1), advantages.reshape(-1)
            returns_f = returns.reshape(-1)
            clipfracs, approx_kl, v_loss = [], torch.zeros(()), torch.zeros(())
            for _epoch in range(cfg.update_epochs):
                order = torch.from_numpy(shuffle_rng.permutation(cfg.batch_size))
                for start in range(0, cfg.batch_size, cfg.minibatch_size):
                    mb = order[start:start + cfg.minibatch_size]
                    _, newlogprob, entropy, newvalue = agent.get_action_and_value(obs_f[mb], actions_f[mb])
                    logratio = newlogprob - logprobs_f[mb]
                    ratio = logratio.exp()
                    with torch.no_grad():
                        approx_kl = ((ratio - 1) - logratio).mean()
                        clipfracs.append(((ratio - 1.0).abs() > cfg.clip_coef).float().mean().item())
                    mb_advantages = advantages_f[mb]
                    mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)
                    pg_loss1 = -mb_advantages * ratio
                    pg_loss2 = -mb_advantages * torch.clamp(ratio, 1 - cfg.clip_coef, 1 + cfg.clip_coef)
                    pg_loss = torch.max(pg_loss1, pg_loss2).mean()
                    v_loss = 0.5 * ((newvalue - returns_f[mb]) ** 2).mean()
                    entropy_loss = entropy.mean()
                    loss = pg_loss - cfg.ent_coef * entropy_loss + cfg.vf_coef * v_loss
                    optimizer.zero_grad()
                    loss.backward()
                    # actor and critic clipped apart: a large value error must not scale the policy's step to 0
                    torch.nn.utils.clip_grad_norm_(actor_params, cfg.max_grad_norm)
                    torch.nn.utils.clip_grad_norm_(agent.critic.parameters(), cfg.max_grad_norm)
                    optimizer.step()
                if cfg.target_kl is not None and approx_kl.item() > cfg.target_kl:
                    break

            # -- records ------------------------------------------------------------------------------
            wall = time.perf_counter() - t_start
            mean_return = float(np.mean(finished_returns)) if finished_returns else None
            mean_length = float(np.mean(finished_lengths)) if finished_lengths else None
            std = torch.exp(agent.actor_logstd.detach()).view(-1).tolist()
            eval_cols = ["", "", "", ""]
            if iteration % cfg.eval_every_iterations == 0 or iteration == cfg.num_iterations:
                last_eval = evaluate()
                o = last_eval["overall"]
                eval_cols = [o["success_rate"], o["range_rms_m"], o["azimuth_rms_deg"], o["elevation_rms_deg"]]
                eval_rows.append((global_step, o["success_rate"], o["range_rms_m"] or math.nan,
                                  o["azimuth_rms_deg"] or math.nan))
                bar.set_postfix({"ok": f"{o['success_rate']:.0%}", "range": f"{o['range_rms_m'] or math.nan:.2f}"},
                                refresh=False)
            writer.writerow([iteration, global_step, episodes, "" if mean_return is None else f"{mean_return:.6g}",
                             "" if mean_length is None else f"{mean_length:.1f}",
                             cfg.curriculum.index(stage) if stage is not None else "", f"{lr_now:.3g}",
                             f"{std[0]:.4g}", f"{std[1]:.4g}", f"{approx_kl.item():.4g}",
                             f"{np.mean(clipfracs):.4g}", f"{v_loss.item():.4g}", *eval_cols, f"{wall:.2f}"])
            csv_file.flush()
            iteration_rows.append((global_step, mean_return))
            bar.update(cfg.batch_size)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        stop.restore()
        csv_file.close()
    wall = time.perf_counter() - t_start
    with open(rec_dir / "eval.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["global_step", "success_rate", "range_rms_m", "azimuth_rms_deg"])
        w.writerows(eval_rows)
    _plot_curves(rec_dir / "returns.png", iteration_rows, eval_rows, preset.name)
    returns_done = [r for _, r in iteration_rows if r is not None]
    metrics: dict[str, Any] = {"train_wall_s": round(wall, 1), "train_episodes": episodes,
                               "mean_return_last_iteration": returns_done[-1] if returns_done else None}
    if last_eval is not None and not interrupted:
        metrics["eval"] = last_eval
    save_policy_keep_records(out_dir, manifest(global_step, metrics), agent.numpy_weights())
    return TrainResult(out_dir, global_step, episodes, returns_done[-1] if returns_done else None, wall, interrupted)
