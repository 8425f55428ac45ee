#!/usr/bin/env python3
"""Sanity check of the TD3 training loop on a solved task: gymnasium's Pendulum-v1.

When a formation preset fails to learn, this separates "the learner is broken" from "the
task or its reward is hard": ``formation_bridge.learning.trainer.train`` runs unchanged, with the
formation env swapped for N Pendulum-v1 envs behind the same batched interface (module
attributes are swapped; no training code is touched). CleanRL's TD3 solves Pendulum
(return about -150) in ~20k steps.

    python scripts/sanity_td3_pendulum.py      # ~4 min on 2 cores; prints first and last returns
"""

from __future__ import annotations

import csv
import tempfile

import gymnasium as gym
import numpy as np

import formation_bridge.learning.trainer as learn


class PendulumVec:
    """N Pendulum-v1 envs with FormationVecEnv's batched reset/step and autoreset contract."""

    def __init__(self, config, n, seed=None, autoreset=True, rng=None):
        self.n = n
        self.envs = [gym.make("Pendulum-v1") for _ in range(n)]
        self.observation_size, self.action_size = 3, 1
        self.rng = np.random.default_rng(seed)
        self.control_hz = 20.0

    def _seed(self) -> int:
        return int(self.rng.integers(1 << 30))

    def reset(self, seed=None, mask=None):
        return np.array([e.reset(seed=self._seed())[0] for e in self.envs], np.float32), {}

    def step(self, action):
        obs, rewards, terminated, truncated = [], [], [], []
        final = np.zeros((self.n, 3), np.float32)
        for i, env in enumerate(self.envs):
            o, r, term, trunc, _ = env.step(2.0 * action[i])  # Pendulum's torque range is +-2
            if term or trunc:
                final[i] = o
                o, _ = env.reset(seed=self._seed())
            obs.append(o)
            rewards.append(r)
            terminated.append(term)
            truncated.append(trunc)
        return (np.array(obs, np.float32), np.array(rewards), np.array(terminated), np.array(truncated),
                {"final_observation": final})


def pendulum_manifest(*args, **kwargs):
    return {"architecture": {"layers": learn.mlp_manifest_layers("actor", [3, 256, 256, 1]), "output": "tanh"},
            "observation": {"features": ["cos", "sin", "omega"], "offset": [0.0] * 3, "scale": [1.0] * 3},
            "action": {"names": ["torque"], "low": [-2.0], "high": [2.0]}, "control_hz": 20.0}


def no_evaluation(*args, **kwargs):
    return {"mean_return": 0.0, "overall": {"success_rate": 0.0, "range_rms_m": 0.0, "azimuth_rms_deg": 0.0}}


def main() -> None:
    # swap the formation env, its evaluation and its manifest for the Pendulum ones
    learn.FormationVecEnv = PendulumVec
    learn.evaluate_controller = no_evaluation
    learn.policy_manifest = pendulum_manifest
    preset = learn.load_preset("default", overrides={"train": {
        "total_steps": 24000, "n_envs": 4, "random_steps": 4000, "learning_starts": 4000, "updates_per_step": 1.0,
        "eval_every_steps": 10**9, "checkpoint_every_steps": 10**9, "torch_threads": 2}})
    out = tempfile.mkdtemp(prefix="pendulum-")
    learn.train(preset, out, seed=0, progress=False)
    with open(f"{out}/train/metrics.csv") as f:
        returns = [float(row["episode_return"]) for row in csv.DictReader(f) if row["episode_return"]]
    print("first 8 episode returns:", np.round(returns[:8]).tolist())
    print("last 8 episode returns: ", np.round(returns[-8:]).tolist())


if __name__ == "__main__":
    main()
