# TD3 from scratch (no base law): the first attempt at our controller, kept for the record. It did
# not learn to close on the leader in 200k steps (docs/learning.md); the default preset is residual.
name: td3_scratch
description: "TD3 from scratch (did not learn, docs/learning.md), normalised observation and reward, noisy sensing"
env:
  scenarios: [circle_paper, figure8, racetrack, speed_steps, spiral, random, random, random]
  obs_source: sensor
  sensor: estimate                       # the bridge feeds the policy EKF estimates (configs/sensors.yaml)
  observation: [sp_fwd_m, sp_right_m, e_along_m, e_cross_m, sin_dchi, cos_dchi, e_r, sin_e_eta, cos_e_eta,
                sin_eta_f, cos_eta_f, e_xi, dV, V_f_n, phi_l, phi_f, climb_l, prev_action]
  action: {roll_deg: 45.0}               # airspeed command range = the envelope's [min, max]
  # bounded costs (max 3.6 per step): the far-field pull dominates so that every metre of closing
  # pays; ending an episode early (-500 < -3.6 / (1 - gamma)) never pays
  reward: {position_log: 3.0, position_fine: 0.3, eta_fine: 0.2, xi_fine: 0.1, action_rate_sq: 0.1,
           terminal_penalty: 500.0}
  altitude_mode: formation
  episode_steps: 1200                    # 60 s at 20 Hz
  control_hz: 20
  collision_range_m: 3.0
  lost_range_m: 1500.0
train:
  algorithm: td3
  actor_hidden: [256, 256]
  actor_output: tanh
  critic: mlp
  critic_hidden: [256, 256]
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  total_steps: 600000
  n_envs: 16
  random_steps: 20000
  learning_starts: 20000
  updates_per_step: 0.25
  exploration: gaussian
  exploration_sigma: [0.1]
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  eval_every_steps: 100000
  eval_episodes: 16
  checkpoint_every_steps: 100000
  torch_threads: 2
