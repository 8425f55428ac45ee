name: default
env:
  scenarios:
  - circle_paper
  - figure8
  - racetrack
  - speed_steps
  - spiral
  - circle_stacked
  - random
  - random
  airframe: aerosonde
  sensor: estimate
  obs_source: sensor
  observation:
  - e_along_5m
  - e_cross_5m
  - e_along_m
  - e_cross_m
  - sin_dchi
  - cos_dchi
  - e_xi
  - dV
  - V_f_n
  - phi_l
  - phi_f
  - climb_l
  - prev_action
  action:
    airspeed_mps: null
    roll_deg: 45.0
    altitude: false
    altitude_offset_m: 30.0
    base: baseline
    residual_scale:
    - 0.05
    - 0.05
    base_gains:
      k_position_per_s: 0.25
      v_correction_max_mps: 8.0
      k_course_per_s: 0.8
      separation_m: 10.0
      separation_fraction: 0.5
      lookahead_s: 10.0
      imminent_s: 1.5
      airspeed_lead: 3.0
      airspeed_lead_deadband_mps: 0.5
      leader_airspeed_feedforward: 1.0
      leader_airspeed_feedforward_fade_s: 4.0
      brake_mps2: 1.15
      brake_lag_s: 2.1
  reward:
    rho_sq: 0.0
    eta_sq_unwrapped: 0.0
    eta_sq: 0.0
    range_abs: 0.0
    range_sq: 0.0
    position_abs: 0.0
    position_log: 1.0
    position_fine: 1.0
    eta_fine: 0.3
    xi_fine: 0.1
    xi_sq: 0.0
    action_rate_sq: 0.1
    residual_sq: 2.0
    terminal_penalty: 500.0
  altitude_mode: formation
  episode_steps: 2400
  control_hz: 20.0
  collision_range_m: 3.0
  lost_range_m: 1500.0
  start_range_m:
  - 40.0
  - 100.0
  random_duration_s: 120.0
  sim: jsbsim
  estimator: none
train:
  algorithm: td3
  actor_hidden:
  - 128
  - 128
  actor_output: tanh
  actor_zero_output: true
  actor_anchor: true
  critic: mlp
  critic_hidden:
  - 128
  - 128
  actor_lr: 3.0e-05
  critic_lr: 0.0003
  gamma: 0.95
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  total_steps: 160000
  n_envs: 16
  random_steps: 0
  learning_starts: 10000
  updates_per_step: 0.5
  exploration: gaussian
  exploration_sigma:
  - 0.3
  ou_theta: 0.15
  policy_delay: 2
  critic_warmup_updates: 20000
  target_noise: 0.2
  target_noise_clip: 0.5
  eval_every_steps: 160000
  eval_episodes: 8
  checkpoint_every_steps: 80000
  torch_threads: 1
description: residual TD3 on the guidance law, all manoeuvres, noisy sensing
