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
    - 0.15
    - 0.15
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
seed: 0
global_step: 160000
git_commit: b970a4bd00518a54aecd00e4c074c0bef0c1bce5
metrics:
  train_wall_s: 522.7
  train_episodes: 64
  final_episode_return: -1769.5128242478158
  mean_return_last_10: -1756.2356191102797
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.050003391583587894
      azimuth_rms_deg: 0.2520281719505079
      elevation_rms_deg: 0.020595232978298204
      range_max_m: 0.12763366260424291
      azimuth_max_deg: 0.4657572298344255
      elevation_max_deg: 0.07603579792074071
      settling_time_s: 23.750000000000203
      overshoot_pct: 6.5585962698603355
      control_effort:
        roll_deg: 0.7245637157326691
        airspeed_mps: 0.1974180816512796
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.690034930820197
      mean_return: -852.2869571891913
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.636926457158348
      azimuth_rms_deg: 5.174183138408176
      elevation_rms_deg: 0.7147374868160106
      range_max_m: 5.11605513876146
      azimuth_max_deg: 21.371402300464194
      elevation_max_deg: 2.6365887598145195
      settling_time_s: null
      overshoot_pct: 26.864970616750412
      control_effort:
        roll_deg: 1.459398977575335
        airspeed_mps: 0.324863021560335
      policy_step_us: null
      failures: 0
      closest_approach_m: 8.33457714893914
      mean_return: -1652.9709482966737
      airspeed_clamp_fraction: 0.0
    - scenario: racetrack
      episodes: 8
      success_rate: 0.0
      range_rms_m: 1.8908767101159698
      azimuth_rms_deg: 6.5420889934459945
      elevation_rms_deg: 0.5105522610055112
      range_max_m: 5.811751090076175
      azimuth_max_deg: 19.158555601179682
      elevation_max_deg: 1.5185228543376668
      settling_time_s: 105.49999999999615
      overshoot_pct: 16.897493177260763
      control_effort:
        roll_deg: 0.6290667876445766
        airspeed_mps: 0.2854778202722377
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.201848295528869
      mean_return: -1725.037782140109
      airspeed_clamp_fraction: 0.0
    - scenario: speed_steps
      episodes: 8
      success_rate: 0.0
      range_rms_m: 3.863327149570144
      azimuth_rms_deg: 5.243581330735182
      elevation_rms_deg: 0.9751663026399625
      range_max_m: 10.20646016907185
      azimuth_max_deg: 16.466443791880664
      elevation_max_deg: 2.7699818119198216
      settling_time_s: 113.59999999999569
      overshoot_pct: 12.843546244746546
      control_effort:
        roll_deg: 0.5128956394537961
        airspeed_mps: 0.24353462452210273
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.293419181030337
      mean_return: -1366.1389580977511
      airspeed_clamp_fraction: 0.0
    - scenario: spiral
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.29681275598158285
      azimuth_rms_deg: 1.6600076911176762
      elevation_rms_deg: 0.6075345432191757
      range_max_m: 1.0713058274133829
      azimuth_max_deg: 4.521645330908817
      elevation_max_deg: 4.342536370900302
      settling_time_s: 116.34999999999553
      overshoot_pct: 1.5417809553788744
      control_effort:
        roll_deg: 0.6076191950048274
        airspeed_mps: 0.23067676424333677
      policy_step_us: null
      failures: 0
      closest_approach_m: 19.2755627202463
      mean_return: -968.0356402050938
      airspeed_clamp_fraction: 0.0
    - scenario: circle_stacked
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.0806541236456548
      azimuth_rms_deg: 0.1560307944204563
      elevation_rms_deg: 0.026498905132666915
      range_max_m: 0.18229524567699684
      azimuth_max_deg: 0.281561956267527
      elevation_max_deg: 0.07260359420984339
      settling_time_s: 22.400000000000183
      overshoot_pct: 1.9192869204672187
      control_effort:
        roll_deg: 1.0596222699301425
        airspeed_mps: 0.20299555580939876
      policy_step_us: null
      failures: 0
      closest_approach_m: 9.003635827586841
      mean_return: -775.0776322215418
      airspeed_clamp_fraction: 0.0
    - scenario: circle_paper
      episodes: 8
      success_rate: 0.25
      range_rms_m: 2.713948907233201
      azimuth_rms_deg: 8.270938476611033
      elevation_rms_deg: 1.022758481314268
      range_max_m: 27.03030448624386
      azimuth_max_deg: 54.577925121625206
      elevation_max_deg: 23.746363176560738
      settling_time_s: 102.09999999999634
      overshoot_pct: 16.579628383573635
      control_effort:
        roll_deg: 0.7008780144370993
        airspeed_mps: 0.2922907530868964
      policy_step_us: null
      failures: 1
      closest_approach_m: 2.9696955137561396
      mean_return: -1649.125401006017
      airspeed_clamp_fraction: 0.0
    - scenario: circle_paper
      episodes: 8
      success_rate: 0.25
      range_rms_m: 2.3831361099294384
      azimuth_rms_deg: 5.299803280831495
      elevation_rms_deg: 0.777837526170788
      range_max_m: 15.592312544200862
      azimuth_max_deg: 25.880217744712464
      elevation_max_deg: 3.6619783692855505
      settling_time_s: 101.89999999999635
      overshoot_pct: 10.252358013803075
      control_effort:
        roll_deg: 0.5971781538831965
        airspeed_mps: 0.2824555239955737
      policy_step_us: null
      failures: 0
      closest_approach_m: 14.407687455799138
      mean_return: -1196.3030575107994
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 64
      success_rate: 0.3125
      range_rms_m: 2.0015102528390667
      azimuth_rms_deg: 4.95487225065163
      elevation_rms_deg: 0.6840827169558292
      range_max_m: 27.03030448624386
      azimuth_max_deg: 54.577925121625206
      elevation_max_deg: 23.746363176560738
      settling_time_s: 105.42499999999615
      overshoot_pct: 13.565210115517816
      control_effort:
        roll_deg: 0.8406453691851359
        airspeed_mps: 0.26099582218029693
      policy_step_us: null
      failures: 1
      closest_approach_m: 2.9696955137561396
      mean_return: -1273.1220470833973
    mean_return: -1273.1220470833973
weights_sha256: 64ef29be7db96186b47b8242d367da14fc34ab8ab5f1b251ce2531cec9e64f5b
