name: scratch
env:
  scenarios:
  - circle_paper
  - circle_stacked
  - figure8
  - racetrack
  - speed_steps
  - spiral
  - random
  - random
  airframe: aerosonde
  sensor: estimate
  obs_source: sensor
  observation:
  - sp_fwd_m
  - sp_right_m
  - e_along_5m
  - e_cross_5m
  - e_along_m
  - e_cross_m
  - e_along_rate
  - e_cross_rate
  - sin_dchi
  - cos_dchi
  - e_xi
  - dV
  - V_f_n
  - V_l_n
  - phi_l
  - phi_f
  - climb_l
  - V_err_l
  - prev_action
  action:
    airspeed_mps: null
    roll_deg: 45.0
    altitude: false
    altitude_offset_m: 30.0
    base: none
    residual_scale:
    - 0.25
    - 0.25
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
    out_of_band: 0.5
    proximity: 5.0
    action_rate_sq: 0.1
    residual_sq: 0.0
    terminal_penalty: 1000.0
  altitude_mode: formation
  episode_steps: 600
  control_hz: 10.0
  collision_range_m: 3.0
  lost_range_m: 1500.0
  start_range_m: null
  random_duration_s: 120.0
  sim: kinematic
  estimator: none
  estimator_tuning: {}
train: null
ppo:
  actor_hidden:
  - 64
  - 64
  critic_hidden:
  - 64
  - 64
  activation: relu
  log_std_init: -0.5
  learning_rate: 0.0003
  anneal_lr: true
  total_steps: 8000000
  n_envs: 512
  num_steps: 16
  gamma: 0.99
  gae_lambda: 0.95
  num_minibatches: 4
  update_epochs: 4
  clip_coef: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  target_kl: null
  reward_scale: 0.02
  curriculum:
  - until_fraction: 0.25
    scenarios:
    - circle_paper
    - circle_stacked
    start_range_m:
    - 20.0
    - 60.0
  - until_fraction: 1.0
    scenarios:
    - circle_paper
    - circle_stacked
    - figure8
    - racetrack
    - speed_steps
    - spiral
    - random
    - random
    start_range_m: null
  response:
    roll_tau_s:
    - 0.25
    - 0.6
    roll_rate_max_deg_s:
    - 40.0
    - 80.0
    airspeed_tau_s:
    - 1.2
    - 3.0
    accel_max_mps2:
    - 1.2
    - 3.0
  eval_every_iterations: 100
  eval_scenarios:
  - circle_paper
  - figure8
  eval_episodes: 8
  eval_episode_steps: 2400
  torch_threads: 1
description: PPO from scratch, no guidance law; all manoeuvres, EKF-level sensing,
  randomised autopilot response
