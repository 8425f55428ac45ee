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
git_commit: b7de37b60655f2eb4fad4336b02b834672ec9ada
metrics:
  train_wall_s: 412.0
  train_episodes: 13450
  mean_return_last_iteration: -480.6680704484041
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.06146806987142859
      azimuth_rms_deg: 0.09504870861497033
      elevation_rms_deg: 0.024736560503618953
      range_max_m: 0.209629921826469
      azimuth_max_deg: 0.307073919457581
      elevation_max_deg: 0.07850419080866416
      settling_time_s: 17.199999999999974
      overshoot_pct: 1.1042231252773793
      control_effort:
        roll_deg: 3.4112396802437206
        airspeed_mps: 1.2853433128480878
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.349996690089078
      post_settle:
        range_rms_m: 0.06281520826718369
        azimuth_rms_deg: 0.09080871895828892
        elevation_rms_deg: 0.025349512471996998
      mean_return: -388.3982325590678
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 3.460809253214697
      azimuth_rms_deg: 12.74168846485029
      elevation_rms_deg: 0.024005431304503094
      range_max_m: 12.181207075211013
      azimuth_max_deg: 33.59302571324236
      elevation_max_deg: 0.06733133894378183
      settling_time_s: null
      overshoot_pct: 20.100407743510672
      control_effort:
        roll_deg: 3.1619962712240044
        airspeed_mps: 0.9292099993483158
      policy_step_us: null
      failures: 0
      closest_approach_m: 6.074344222346301
      post_settle:
        range_rms_m: 3.2096596986320005
        azimuth_rms_deg: 12.301337461218392
        elevation_rms_deg: 0.024838449664342913
      mean_return: -1757.156919004421
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 16
      success_rate: 0.5
      range_rms_m: 2.4475476512981507
      azimuth_rms_deg: 9.009984994224693
      elevation_rms_deg: 0.0243737374818104
      range_max_m: 12.181207075211013
      azimuth_max_deg: 33.59302571324236
      elevation_max_deg: 0.07850419080866416
      settling_time_s: 17.199999999999974
      overshoot_pct: 10.58175449482999
      control_effort:
        roll_deg: 3.2889798247559825
        airspeed_mps: 1.1215031553170491
      policy_step_us: null
      failures: 0
      closest_approach_m: 6.074344222346301
      post_settle:
        range_rms_m: 2.27000673252439
        azimuth_rms_deg: 8.69859613840687
        elevation_rms_deg: 0.0250952820695049
      mean_return: -1072.7775757817444
    mean_return: -1072.7775757817444
weights_sha256: cedb4cf3ebf15ae7400b25b2ff267fb10db1943f8ad073b07daabd3da06a5e3c
