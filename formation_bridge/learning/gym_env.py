"""The single-world Gymnasium env over :class:`~formation_bridge.learning.env.FormationVecEnv`
(what Gymnasium's ``check_env`` and Stable-Baselines3 take). The only module that imports gymnasium."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from formation_bridge.learning.env import EnvConfig, FormationVecEnv


class FormationEnv(gym.Env):
    """Single-world Gymnasium env over :class:`FormationVecEnv` (no autoreset)."""

    metadata = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None) -> None:
        self.config = config or EnvConfig()
        self._vec = FormationVecEnv(self.config, 1, autoreset=False)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self._vec.observation_size,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (self._vec.action_size,), np.float32)

    @property
    def vec(self) -> FormationVecEnv:
        return self._vec

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._vec.rng = self.np_random
        obs, _ = self._vec.reset()
        return obs[0], {"scenario": self._vec.scenario_names[0]}

    def step(self, action):
        obs, rew, terminated, truncated, info = self._vec.step(np.asarray(action, dtype=float)[None, :])
        return (obs[0], float(rew[0]), bool(terminated[0]), bool(truncated[0]),
                {k: v[0] for k, v in info.items() if isinstance(v, np.ndarray)})
