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
      brake_mps2: 1.15
      brake_lag_s: 2.1
      clear_by_turning: true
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
git_commit: 8f24412e9d2fe3ec4476ae901d42e61dd54fc2a3
metrics:
  train_wall_s: 615.1
  train_episodes: 64
  final_episode_return: -1703.8134943018965
  mean_return_last_10: -1627.2664555829529
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.04871919396410076
      azimuth_rms_deg: 0.03050620880734871
      elevation_rms_deg: 0.02038225204636512
      range_max_m: 0.11677711936010837
      azimuth_max_deg: 0.09550209813303204
      elevation_max_deg: 0.07818525531737705
      settling_time_s: 22.92500000000019
      overshoot_pct: 6.624391017761727
      control_effort:
        roll_deg: 0.7266995538606611
        airspeed_mps: 0.1396761132922732
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.525446876734087
      mean_return: -769.0319716975814
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.6680891274904236
      azimuth_rms_deg: 5.222264322703772
      elevation_rms_deg: 0.7204042257359047
      range_max_m: 5.152743407215112
      azimuth_max_deg: 21.60233258463978
      elevation_max_deg: 2.6565485473796313
      settling_time_s: null
      overshoot_pct: 24.01569064894487
      control_effort:
        roll_deg: 1.1676303015883602
        airspeed_mps: 0.2708298681928147
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.177904830849322
      mean_return: -1604.092578208879
      airspeed_clamp_fraction: 0.0
    - scenario: racetrack
      episodes: 8
      success_rate: 0.0
      range_rms_m: 1.8978379358213964
      azimuth_rms_deg: 6.595603649904054
      elevation_rms_deg: 0.5147032061913588
      range_max_m: 5.774643756470187
      azimuth_max_deg: 19.470337077146766
      elevation_max_deg: 1.5383107766722004
      settling_time_s: 104.94999999999618
      overshoot_pct: 16.900463385732607
      control_effort:
        roll_deg: 0.6137513467545812
        airspeed_mps: 0.24502820722766738
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.916672349365967
      mean_return: -1706.940225919262
      airspeed_clamp_fraction: 0.0
    - scenario: speed_steps
      episodes: 8
      success_rate: 0.0
      range_rms_m: 1.1129703661572055
      azimuth_rms_deg: 1.0977472532705286
      elevation_rms_deg: 0.555069521347262
      range_max_m: 3.317583205667347
      azimuth_max_deg: 3.600205322240469
      elevation_max_deg: 1.496472888552149
      settling_time_s: 101.79999999999636
      overshoot_pct: 9.035114970860409
      control_effort:
        roll_deg: 0.4943773351858884
        airspeed_mps: 0.2587003462135223
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.111511611248059
      mean_return: -1024.7936569995313
      airspeed_clamp_fraction: 0.0
    - scenario: spiral
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.3151207888067435
      azimuth_rms_deg: 1.3817468062508096
      elevation_rms_deg: 0.6117706422003005
      range_max_m: 0.9678644332126574
      azimuth_max_deg: 4.437071661966886
      elevation_max_deg: 4.334486744681402
      settling_time_s: null
      overshoot_pct: 0.6540578693998281
      control_effort:
        roll_deg: 0.563654676397707
        airspeed_mps: 0.17622744455667427
      policy_step_us: null
      failures: 0
      closest_approach_m: 19.43833609269132
      mean_return: -936.1787310133525
      airspeed_clamp_fraction: 0.0
    - scenario: circle_stacked
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.02794143637458804
      azimuth_rms_deg: 0.028263967815450614
      elevation_rms_deg: 0.01977908918211373
      range_max_m: 0.09359596812760174
      azimuth_max_deg: 0.11251659237153386
      elevation_max_deg: 0.07131150605872627
      settling_time_s: 21.27500000000017
      overshoot_pct: 1.9601179484951836
      control_effort:
        roll_deg: 1.3315720369577484
        airspeed_mps: 0.1475716800786061
      policy_step_us: null
      failures: 0
      closest_approach_m: 8.610185914908445
      mean_return: -669.9912820393824
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 3.407133408801255
      azimuth_rms_deg: 11.150619299586674
      elevation_rms_deg: 1.071617559065688
      range_max_m: 20.732473384216817
      azimuth_max_deg: 66.332453906539
      elevation_max_deg: 8.194190558762067
      settling_time_s: 107.87499999999602
      overshoot_pct: 16.396162791402183
      control_effort:
        roll_deg: 0.5920426311039807
        airspeed_mps: 0.26673123201664406
      policy_step_us: null
      failures: 0
      closest_approach_m: 9.267526615783183
      mean_return: -1578.6067936961015
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 2.2042235892498496
      azimuth_rms_deg: 4.564346474480077
      elevation_rms_deg: 0.7464129726845617
      range_max_m: 16.64093328645353
      azimuth_max_deg: 28.331772212321418
      elevation_max_deg: 3.7247866079003455
      settling_time_s: 104.34999999999621
      overshoot_pct: 6.968138856767988
      control_effort:
        roll_deg: 0.560807956856136
        airspeed_mps: 0.24007401965883882
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.359066713546468
      mean_return: -1077.1889204248475
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 64
      success_rate: 0.3125
      range_rms_m: 1.6528932981630409
      azimuth_rms_deg: 5.232824337959445
      elevation_rms_deg: 0.6297390628631159
      range_max_m: 20.732473384216817
      azimuth_max_deg: 66.332453906539
      elevation_max_deg: 8.194190558762067
      settling_time_s: 101.64999999999637
      overshoot_pct: 11.782293768887513
      control_effort:
        roll_deg: 0.8115080986431729
        airspeed_mps: 0.22400823746640486
      policy_step_us: null
      failures: 0
      closest_approach_m: 8.610185914908445
      mean_return: -1170.8530199998672
    mean_return: -1170.8530199998672
weights_sha256: 99a0ec6c5c1313728003358f93b9d6c559625be4ced2945dcb730151c4fb5ccd
