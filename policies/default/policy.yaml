format: formation_bridge.policy/1
preset: default
description: residual TD3 on the guidance law, all manoeuvres, noisy sensing
architecture:
  layers:
  - name: actor.0
    inputs: 14
    outputs: 128
    activation: relu
  - name: actor.1
    inputs: 128
    outputs: 128
    activation: relu
  - name: actor.2
    inputs: 128
    outputs: 2
    activation: none
  output: tanh
  anchor_zero:
  - 0
  - 1
  - 2
  - 3
  - 6
observation:
  features:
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
  units:
  - 5.0 m
  - 5.0 m
  - 50.0 m
  - 50.0 m
  - '1'
  - '1'
  - rad
  - 6.0 m/s
  - 6.0 m/s
  - pi/4 rad
  - pi/4 rad
  - 4.0 m/s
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
control_hz: 20.0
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
      clear_by_turning: true
      opening_passes_either_side: true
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
seed: 0
global_step: 160000
git_commit: 70f622a2c53db5b1010614dc09fb1d50c41b6fa9
metrics:
  train_wall_s: 729.4
  train_episodes: 64
  final_episode_return: -1764.0847192612268
  mean_return_last_10: -1649.5249054468982
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.04683480955592814
      azimuth_rms_deg: 0.07296713519915027
      elevation_rms_deg: 0.02069399328388068
      range_max_m: 0.12764730038994543
      azimuth_max_deg: 0.23841933648667388
      elevation_max_deg: 0.07696454289395138
      settling_time_s: 23.850000000000204
      overshoot_pct: 6.814375428218039
      control_effort:
        roll_deg: 0.6499273609143128
        airspeed_mps: 0.19663209502444423
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.54481473205064
      mean_return: -786.1805402842101
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.684808901114367
      azimuth_rms_deg: 5.22643701734726
      elevation_rms_deg: 0.720436500751684
      range_max_m: 5.138051714828432
      azimuth_max_deg: 21.60526760659571
      elevation_max_deg: 2.6594173983703016
      settling_time_s: null
      overshoot_pct: 24.23689579155542
      control_effort:
        roll_deg: 1.3590777957911027
        airspeed_mps: 0.282350522084902
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.410815359774034
      mean_return: -1617.809761028498
      airspeed_clamp_fraction: 0.0
    - scenario: racetrack
      episodes: 8
      success_rate: 0.0
      range_rms_m: 1.906953858157719
      azimuth_rms_deg: 6.641094319066175
      elevation_rms_deg: 0.5150140335819177
      range_max_m: 5.710164500208329
      azimuth_max_deg: 19.643738205204322
      elevation_max_deg: 1.5246508798721696
      settling_time_s: 105.02499999999617
      overshoot_pct: 16.929428821838595
      control_effort:
        roll_deg: 0.6187549191265692
        airspeed_mps: 0.28574215225656374
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.968576324014819
      mean_return: -1717.820889277883
      airspeed_clamp_fraction: 0.0
    - scenario: speed_steps
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.6077500348332947
      azimuth_rms_deg: 1.1054754810382768
      elevation_rms_deg: 0.6402679416870899
      range_max_m: 1.9680341766054603
      azimuth_max_deg: 3.554885860179269
      elevation_max_deg: 1.911149974969257
      settling_time_s: 94.74999999999676
      overshoot_pct: 9.210396178434141
      control_effort:
        roll_deg: 0.5029774752549635
        airspeed_mps: 0.29887848955278934
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.170817944620588
      mean_return: -1026.1588575685355
      airspeed_clamp_fraction: 0.0
    - scenario: spiral
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.24369947819993718
      azimuth_rms_deg: 1.84471632903775
      elevation_rms_deg: 0.6098651563087675
      range_max_m: 0.9421060055417669
      azimuth_max_deg: 5.05302024249162
      elevation_max_deg: 4.362638312692515
      settling_time_s: 116.9999999999955
      overshoot_pct: 1.495882297894752
      control_effort:
        roll_deg: 0.5849564997870551
        airspeed_mps: 0.22246941660297745
      policy_step_us: null
      failures: 0
      closest_approach_m: 19.480658719876
      mean_return: -1006.1976085502024
      airspeed_clamp_fraction: 0.0
    - scenario: circle_stacked
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.04560884793234608
      azimuth_rms_deg: 0.08347515417022411
      elevation_rms_deg: 0.02138009841488068
      range_max_m: 0.11380513138008297
      azimuth_max_deg: 0.1864535822467502
      elevation_max_deg: 0.07769013093880754
      settling_time_s: 22.22500000000018
      overshoot_pct: 1.9776921322817356
      control_effort:
        roll_deg: 1.0374185242571674
        airspeed_mps: 0.20023347291415655
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.28121352158469
      mean_return: -728.5153552100869
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 3.325587285246712
      azimuth_rms_deg: 11.61944266392202
      elevation_rms_deg: 1.0263773200619228
      range_max_m: 18.253687251867444
      azimuth_max_deg: 69.40577676160906
      elevation_max_deg: 6.290617483162046
      settling_time_s: 107.69999999999602
      overshoot_pct: 16.54012454558301
      control_effort:
        roll_deg: 0.6379183461598847
        airspeed_mps: 0.2954993281879433
      policy_step_us: null
      failures: 0
      closest_approach_m: 11.729044311745287
      mean_return: -1584.6665300820393
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 2.300745536917586
      azimuth_rms_deg: 4.891846259707948
      elevation_rms_deg: 0.7603656815642639
      range_max_m: 16.43714332054661
      azimuth_max_deg: 28.213806181888707
      elevation_max_deg: 3.730921588979511
      settling_time_s: 101.74999999999636
      overshoot_pct: 9.682765522781233
      control_effort:
        roll_deg: 0.5802367523157566
        airspeed_mps: 0.28340484881741723
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.56285667945339
      mean_return: -1137.761138323211
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 64
      success_rate: 0.3125
      range_rms_m: 1.6159911924473596
      azimuth_rms_deg: 5.419856224774312
      elevation_rms_deg: 0.6323209702395843
      range_max_m: 18.253687251867444
      azimuth_max_deg: 69.40577676160906
      elevation_max_deg: 6.290617483162046
      settling_time_s: 94.79999999999676
      overshoot_pct: 12.281231318265878
      control_effort:
        roll_deg: 0.79587748949312
        airspeed_mps: 0.2613874455431465
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.28121352158469
      mean_return: -1200.6388350405832
    mean_return: -1200.6388350405832
weights_sha256: 8c602a8a2dab6c0846196f4efa6833d92a8bd697abe5e8437e5e90bcf66974b0
