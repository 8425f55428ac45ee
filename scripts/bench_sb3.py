"""Stable-Baselines3 on our FormationEnv with the wall-clock budget of our own trainer.

    pip install -e ".[train,bench]"        # stable-baselines3 (the optional bench extra)
    python scripts/bench_sb3.py [--algo td3|ppo] [--budget-s S] [--seed 0] [--episodes 8] [--json]

`--algo td3` (default) against `train --preset default`: the same env (the `default` preset's:
residual on the guidance law, EKF-level sensing, the same observation, reward and worlds), the
same wall clock (367 s), SB3's TD3 with the preset's network sizes, discount, batch, buffer,
exploration noise and update ratio (0.5 gradient updates per environment step: 8 per step of the
16 worlds). What SB3 cannot take from the preset: the zero-initialised last layer (SB3 initialises
its actor randomly, so its residual starts as a small random correction) and the critic warm-up.

`--algo ppo` against `train --preset scratch` (no guidance law): the `scratch` preset's env,
observation and reward (scaled by its `reward_scale`), its 64-64 networks, learning rate, discount,
GAE, clip, epochs and value/entropy weights, for the scratch run's 288 s of training. SB3 steps one
Gymnasium env per world (16 worlds, rollouts of 256 steps, minibatches of 1,024) where our trainer
steps 512 batched worlds; it has neither the preset's curriculum, its randomised autopilot
response nor its learning-rate annealing (SB3 keeps the rate constant), which live in our trainer.

Either is SB3 as a user would run it. Then it and the guidance law are evaluated exactly like
`formation-bridge eval --noise none` (kinematic, the EKF on a noise-free sensor, 8 episodes,
seed 0) and the ratios SB3 / law are printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np

SCENARIOS = ("circle_paper", "figure8", "racetrack", "speed_steps")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--algo", choices=["td3", "ppo"], default="td3")
    p.add_argument("--budget-s", type=float, default=None,
                   help="training wall clock (default: our trainer's measured time, BENCHMARKS.md: "
                   "367 s for td3 against the default preset, 288 s for ppo against scratch)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    a.budget_s = a.budget_s or (367.0 if a.algo == "td3" else 288.0)
    try:
        import torch
        from stable_baselines3.common.callbacks import BaseCallback
    except ImportError as err:
        sys.stderr.write(f"bench_sb3: {err.name} is not installed: pip install -e \".[train,bench]\"\n")
        return 2

    from formation_bridge.learning.evaluate import evaluate_controller

    torch.set_num_threads(a.threads)
    model, ec = (_td3 if a.algo == "td3" else _ppo)(a.seed)

    class WallClock(BaseCallback):
        def __init__(self, budget_s: float) -> None:
            super().__init__()
            self.t0 = time.perf_counter()
            self.budget_s = budget_s

        def _on_step(self) -> bool:
            return time.perf_counter() - self.t0 < self.budget_s

    t0 = time.perf_counter()
    model.learn(total_timesteps=10**9, callback=WallClock(a.budget_s))
    train_s = time.perf_counter() - t0
    steps = int(model.num_timesteps)

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs.astype(np.float32), deterministic=True)[0]

    # as `eval --noise none` builds it: the sensor observation through the EKF, a noise-free sensor
    sb3 = evaluate_controller(act, replace(ec, obs_source="sensor"), scenarios=SCENARIOS, episodes=a.episodes,
                              seed=a.seed, noise="none", estimator="ekf")
    law = json.loads(subprocess.run(
        [sys.executable, "-m", "formation_bridge", "eval", "--controller", "baseline", "--noise", "none",
         "--episodes", str(a.episodes), "--seed", str(a.seed), "--scenario", *SCENARIOS, "--json"],
        capture_output=True, text=True, check=True).stdout)
    rows = []
    for s, b in zip(sb3["scenarios"], law["scenarios"], strict=True):
        def ratio(key, s=s, b=b):
            return None if not b[key] else s[key] / b[key]
        rows.append({"scenario": s["scenario"], "sb3_range_rms_m": s["range_rms_m"],
                     "law_range_rms_m": b["range_rms_m"],
                     "sb3_azimuth_rms_deg": s["azimuth_rms_deg"], "law_azimuth_rms_deg": b["azimuth_rms_deg"],
                     "range_ratio": ratio("range_rms_m"), "azimuth_ratio": ratio("azimuth_rms_deg"),
                     "sb3_success": s["success_rate"], "law_success": b["success_rate"],
                     "sb3_failures": s["failures"]})
    out = {"algo": a.algo, "budget_s": a.budget_s, "train_wall_s": train_s, "env_steps": steps,
           "steps_per_s": steps / train_s, "updates": int(model._n_updates), "seed": a.seed,
           "episodes": a.episodes, "scenarios": rows}
    if a.json:
        print(json.dumps(out))
    sys.stderr.write(f"SB3 {a.algo.upper()}: {steps:,} env steps, {model._n_updates:,} updates in {train_s:.0f} s "
                     f"({steps / train_s:.0f} steps/s)\n")
    sys.stderr.write("| scenario | range RMS SB3 / law | azimuth RMS SB3 / law | success SB3 / law |\n"
                     "|---|---|---|---|\n")
    for r in rows:
        sys.stderr.write(f"| {r['scenario']} | {r['sb3_range_rms_m']:.2f} / {r['law_range_rms_m']:.2f} m | "
                         f"{r['sb3_azimuth_rms_deg']:.2f} / {r['law_azimuth_rms_deg']:.2f}° | "
                         f"{r['sb3_success']:.0%} / {r['law_success']:.0%} |\n")
    return 0


def _td3(seed: int):
    """SB3 TD3 on the default preset's env with its hyper-parameters (module docstring)."""
    from stable_baselines3 import TD3
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise

    from formation_bridge.learning.gym_env import FormationEnv
    from formation_bridge.learning.trainer import load_preset

    preset = load_preset("default")
    tc, ec = preset.train, preset.env
    venv = make_vec_env(lambda: FormationEnv(ec), n_envs=tc.n_envs, seed=seed)
    n_act = venv.action_space.shape[0]
    model = TD3("MlpPolicy", venv, learning_rate=tc.critic_lr, buffer_size=tc.buffer_size,
                learning_starts=tc.learning_starts, batch_size=tc.batch_size, tau=tc.tau, gamma=tc.gamma,
                train_freq=(1, "step"), gradient_steps=max(1, round(tc.updates_per_step * tc.n_envs)),
                action_noise=NormalActionNoise(np.zeros(n_act), tc.exploration_sigma[0] * np.ones(n_act)),
                policy_delay=tc.policy_delay, target_policy_noise=tc.target_noise,
                target_noise_clip=tc.target_noise_clip,
                policy_kwargs={"net_arch": list(tc.actor_hidden)}, seed=seed, device="cpu", verbose=0)
    return model, ec


def _ppo(seed: int):
    """SB3 PPO on the scratch preset's env with its hyper-parameters (module docstring)."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from formation_bridge.learning.gym_env import FormationEnv
    from formation_bridge.learning.trainer import load_preset

    preset = load_preset("scratch")
    pc, ec = preset.ppo, preset.env
    venv = make_vec_env(lambda: gym.wrappers.TransformReward(FormationEnv(ec), lambda r: r * pc.reward_scale),
                        n_envs=16, seed=seed)
    act = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[pc.activation]
    model = PPO("MlpPolicy", venv, learning_rate=pc.learning_rate, n_steps=256, batch_size=1024,
                n_epochs=pc.update_epochs, gamma=pc.gamma, gae_lambda=pc.gae_lambda, clip_range=pc.clip_coef,
                ent_coef=pc.ent_coef, vf_coef=pc.vf_coef, max_grad_norm=pc.max_grad_norm,
                policy_kwargs={"net_arch": {"pi": list(pc.actor_hidden), "vf": list(pc.critic_hidden)},
                               "activation_fn": act, "log_std_init": pc.log_std_init},
                seed=seed, device="cpu", verbose=0)
    return model, ec


if __name__ == "__main__":
    raise SystemExit(main())
