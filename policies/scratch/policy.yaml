format: formation_bridge.control.policy/2
preset: scratch
description: PPO from scratch, no guidance law; all manoeuvres, EKF-level sensing,
  randomised autopilot response
architecture:
  layers:
  - name: actor.0
    inputs: 20
    outputs: 64
    activation: relu
  - name: actor.1
    inputs: 64
    outputs: 64
    activation: relu
  - name: actor.2
    inputs: 64
    outputs: 2
    activation: none
  output: tanh
observation:
  features:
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
  units:
  - 50.0 m
  - 50.0 m
  - 5.0 m
  - 5.0 m
  - 50.0 m
  - 50.0 m
  - 5.0 m/s
  - 5.0 m/s
  - '1'
  - '1'
  - rad
  - 6.0 m/s
  - 6.0 m/s
  - 6.0 m/s
  - pi/4 rad
  - pi/4 rad
  - 4.0 m/s
  - m/s
  - action (2)
  - action (2)
  offset:
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  - 0.0
  scale:
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
  - 1.0
action:
  names:
  - airspeed_mps
  - roll_rad
  low:
  - 17.5
  - -0.7853981633974483
  high:
  - 34.0
  - 0.7853981633974483
control_hz: 10.0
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
algorithm: ppo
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
seed: 0
global_step: 7995392
git_commit: cb7540e96fa6477c8f2337c0eaf0f5c5c7a6190a
metrics:
  train_wall_s: 413.8
  train_episodes: 13444
  mean_return_last_iteration: -442.92240088917043
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 0.875
      range_rms_m: 20.37174834707613
      azimuth_rms_deg: 56.22132613941532
      elevation_rms_deg: 1.1092800366353588
      range_max_m: 100.03601538090021
      azimuth_max_deg: 166.01858597973697
      elevation_max_deg: 16.698256427326463
      settling_time_s: 17.399999999999977
      overshoot_pct: 0.6347348286386844
      control_effort:
        roll_deg: 3.2668129441693496
        airspeed_mps: 1.1476830720148357
      policy_step_us: null
      failures: 1
      closest_approach_m: 1.416839216862055
      post_settle:
        range_rms_m: 0.09313427558118742
        azimuth_rms_deg: 0.06747523897018767
        elevation_rms_deg: 0.025245465145695364
      mean_return: -468.32205458219335
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 2.5070160766625667
      azimuth_rms_deg: 17.99744505129337
      elevation_rms_deg: 0.023995251231805403
      range_max_m: 9.733529732653373
      azimuth_max_deg: 43.32188714724071
      elevation_max_deg: 0.06426643569635936
      settling_time_s: null
      overshoot_pct: 14.93433887480249
      control_effort:
        roll_deg: 2.784501828195827
        airspeed_mps: 0.9158859727065417
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.736754559235457
      post_settle:
        range_rms_m: 2.398524614609212
        azimuth_rms_deg: 16.668171593271328
        elevation_rms_deg: 0.02481988225620969
      mean_return: -1982.0032211118346
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 16
      success_rate: 0.4375
      range_rms_m: 14.513670457972438
      azimuth_rms_deg: 41.741738950652426
      elevation_rms_deg: 0.7845629266538856
      range_max_m: 100.03601538090021
      azimuth_max_deg: 166.01858597973697
      elevation_max_deg: 16.698256427326463
      settling_time_s: 17.399999999999977
      overshoot_pct: 8.331985514064387
      control_effort:
        roll_deg: 3.0352526454496602
        airspeed_mps: 1.038273458388978
      policy_step_us: null
      failures: 1
      closest_approach_m: 1.416839216862055
      post_settle:
        range_rms_m: 1.752789787131862
        azimuth_rms_deg: 12.172798704370923
        elevation_rms_deg: 0.025019388501259763
      mean_return: -1225.1626378470141
    mean_return: -1225.1626378470141
weights_sha256: 74357bb8610e023881adc2d97b7e5bdff700711550dcd57c3498b41b7637818e
