format: formation_bridge.control.policy/2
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
git_commit: f5c16ba1225001f7042fc824b966a5131c7a82e3
metrics:
  train_wall_s: 248.6
  train_episodes: 64
  final_episode_return: -1722.1030443613588
  mean_return_last_10: -1652.6353054394344
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.05315600609545566
      azimuth_rms_deg: 0.15565481268178907
      elevation_rms_deg: 0.02072487315016835
      range_max_m: 0.1297170826782228
      azimuth_max_deg: 0.33857482753075147
      elevation_max_deg: 0.07744551404680239
      settling_time_s: 23.6500000000002
      overshoot_pct: 6.573379369961393
      control_effort:
        roll_deg: 0.6506343024518564
        airspeed_mps: 0.20709732020030444
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.603674339372155
      post_settle:
        range_rms_m: 0.0589289930708311
        azimuth_rms_deg: 0.1642757859357581
        elevation_rms_deg: 0.02018348662607567
      mean_return: -809.0264531892177
      airspeed_clamp_fraction: 0.0
    - scenario: figure8
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.6611216952762473
      azimuth_rms_deg: 5.1827327346574315
      elevation_rms_deg: 0.7173074121436236
      range_max_m: 5.075592851164089
      azimuth_max_deg: 21.402266182643935
      elevation_max_deg: 2.647528939762975
      settling_time_s: null
      overshoot_pct: 24.423364079205854
      control_effort:
        roll_deg: 1.6501459680416442
        airspeed_mps: 0.2923006964014804
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.297484510756657
      post_settle:
        range_rms_m: 0.6346778440905948
        azimuth_rms_deg: 3.425649994053794
        elevation_rms_deg: 0.09449194219691308
      mean_return: -1626.0988657098465
      airspeed_clamp_fraction: 0.0
    - scenario: racetrack
      episodes: 8
      success_rate: 0.0
      range_rms_m: 1.8542179812946558
      azimuth_rms_deg: 6.517887404016779
      elevation_rms_deg: 0.507940138443997
      range_max_m: 5.58168541473367
      azimuth_max_deg: 19.267733258778264
      elevation_max_deg: 1.5091081736683818
      settling_time_s: 104.89999999999618
      overshoot_pct: 16.882297936885948
      control_effort:
        roll_deg: 0.6089595008626115
        airspeed_mps: 0.28601727079965666
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.116573957190397
      post_settle:
        range_rms_m: 2.5388597554226355
        azimuth_rms_deg: 8.649395952345095
        elevation_rms_deg: 0.5861840378017521
      mean_return: -1701.4764652004833
      airspeed_clamp_fraction: 0.0
    - scenario: speed_steps
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.6389062725634155
      azimuth_rms_deg: 1.109781271188287
      elevation_rms_deg: 0.6364940351814372
      range_max_m: 2.0613038435931514
      azimuth_max_deg: 3.525976969140228
      elevation_max_deg: 1.9023137087484956
      settling_time_s: 95.12499999999673
      overshoot_pct: 9.13408461486426
      control_effort:
        roll_deg: 0.4862654757669161
        airspeed_mps: 0.29745633075723626
      policy_step_us: null
      failures: 0
      closest_approach_m: 12.16525202595546
      post_settle:
        range_rms_m: 0.901329645073753
        azimuth_rms_deg: 1.5661980187758173
        elevation_rms_deg: 0.8987342808053158
      mean_return: -1024.135642891085
      airspeed_clamp_fraction: 0.0
    - scenario: spiral
      episodes: 8
      success_rate: 0.0
      range_rms_m: 0.3316100904160345
      azimuth_rms_deg: 1.7816326456527758
      elevation_rms_deg: 0.6074043482652484
      range_max_m: 1.1445556056017736
      azimuth_max_deg: 4.914637512130258
      elevation_max_deg: 4.343527840972535
      settling_time_s: 117.0749999999955
      overshoot_pct: 1.6535941818231037
      control_effort:
        roll_deg: 0.5752423990086288
        airspeed_mps: 0.22466347815113294
      policy_step_us: null
      failures: 0
      closest_approach_m: 19.796660600385323
      post_settle:
        range_rms_m: 0.45533860460457626
        azimuth_rms_deg: 2.51609529476584
        elevation_rms_deg: 0.8356650145175609
      mean_return: -984.3012329426497
      airspeed_clamp_fraction: 0.0
    - scenario: circle_stacked
      episodes: 8
      success_rate: 1.0
      range_rms_m: 0.04152404369315808
      azimuth_rms_deg: 0.12216381558196131
      elevation_rms_deg: 0.02050473030346949
      range_max_m: 0.12471565839661025
      azimuth_max_deg: 0.22857968781145357
      elevation_max_deg: 0.06645817453341772
      settling_time_s: 22.10000000000018
      overshoot_pct: 1.8682003892856769
      control_effort:
        roll_deg: 1.0674206476277959
        airspeed_mps: 0.20091905676391486
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.259721830286544
      post_settle:
        range_rms_m: 0.040752797250918515
        azimuth_rms_deg: 0.12057535777270775
        elevation_rms_deg: 0.019260789020021794
      mean_return: -734.5120594097824
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 3.3438706096119915
      azimuth_rms_deg: 11.513422979151851
      elevation_rms_deg: 1.030750017783557
      range_max_m: 18.476201234728265
      azimuth_max_deg: 69.39934895475324
      elevation_max_deg: 6.266177318057966
      settling_time_s: 107.67499999999603
      overshoot_pct: 16.44352528907113
      control_effort:
        roll_deg: 0.6250179877256418
        airspeed_mps: 0.29442706813025143
      policy_step_us: null
      failures: 0
      closest_approach_m: 11.523798765271735
      post_settle:
        range_rms_m: 3.2358711238258016
        azimuth_rms_deg: 10.05306211238518
        elevation_rms_deg: 1.009673678726593
      mean_return: -1578.6971408857737
      airspeed_clamp_fraction: 0.0
    - scenario: random
      episodes: 8
      success_rate: 0.25
      range_rms_m: 2.2567638991352323
      azimuth_rms_deg: 4.788007400324775
      elevation_rms_deg: 0.7562017060129531
      range_max_m: 16.22819827936729
      azimuth_max_deg: 27.40737854682395
      elevation_max_deg: 3.7310115827059005
      settling_time_s: 101.74999999999636
      overshoot_pct: 9.612123749411559
      control_effort:
        roll_deg: 0.565831214084122
        airspeed_mps: 0.2816643039041752
      policy_step_us: null
      failures: 0
      closest_approach_m: 13.771801720632709
      post_settle:
        range_rms_m: 3.0770354532454975
        azimuth_rms_deg: 5.9213981120408885
        elevation_rms_deg: 0.7994362827374891
      mean_return: -1132.01873553025
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 64
      success_rate: 0.3125
      range_rms_m: 1.6074971404626028
      azimuth_rms_deg: 5.35341573373068
      elevation_rms_deg: 0.6306479198551856
      range_max_m: 18.476201234728265
      azimuth_max_deg: 69.39934895475324
      elevation_max_deg: 6.266177318057966
      settling_time_s: 95.8499999999967
      overshoot_pct: 11.888756283207663
      control_effort:
        roll_deg: 0.8612995705906166
        airspeed_mps: 0.26350506859016143
      policy_step_us: null
      failures: 0
      closest_approach_m: 10.259721830286544
      post_settle:
        range_rms_m: 1.864554092962433
        azimuth_rms_deg: 5.379351475504124
        elevation_rms_deg: 0.6631287050879979
      mean_return: -1198.7833244698859
    mean_return: -1198.7833244698859
weights_sha256: d9cec24b11bced232c619f8507648bfdd0ded73fff6d26fb147874ecca2399f5
