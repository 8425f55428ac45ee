name: paper
env:
  scenarios:
  - circle_paper
  airframe: aerosonde
  sensor: null
  obs_source: truth
  observation:
  - rho
  - eta_l
  - eta_f
  - V_l
  - V_f
  action:
    airspeed_mps:
    - 2.0
    - 30.0
    roll_deg: 45.0
    altitude: false
    altitude_offset_m: 30.0
  reward:
    rho_sq: 1.0
    eta_sq_unwrapped: 1.0
    eta_sq: 0.0
    range_abs: 0.0
    range_sq: 0.0
    position_abs: 0.0
    position_log: 0.0
    position_fine: 0.0
    eta_fine: 0.0
    xi_fine: 0.0
    xi_sq: 0.0
    action_rate_sq: 0.0
    terminal_penalty: 0.0
  altitude_mode: formation
  episode_steps: 1000
  control_hz: 10.0
  collision_range_m: 3.0
  lost_range_m: 1500.0
  random_duration_s: 120.0
  sim: kinematic
train:
  algorithm: ddpg
  actor_hidden:
  - 256
  - 400
  - 400
  - 400
  - 400
  actor_output: sigmoid
  critic: paper
  critic_hidden:
  - 256
  - 256
  actor_lr: 1.0e-07
  critic_lr: 1.0e-05
  gamma: 0.99
  tau: 0.001
  batch_size: 64
  buffer_size: 1000000
  total_steps: 400000
  n_envs: 1
  random_steps: 0
  learning_starts: 64
  updates_per_step: 1.0
  exploration: ou
  exploration_sigma:
  - 0.0068
  - 0.121
  ou_theta: 0.015
  policy_delay: 2
  target_noise: 0.2
  target_noise_clip: 0.5
  eval_every_steps: 50000
  eval_episodes: 8
  checkpoint_every_steps: 50000
  torch_threads: 1
description: DDPG as in the paper (Sec. III-IV), on its circular orbit
