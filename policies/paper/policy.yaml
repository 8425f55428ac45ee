format: formation_bridge.control.policy/2
preset: paper
description: DDPG as in the paper (Sec. III-IV), on its circular orbit
architecture:
  layers:
  - name: actor.0
    inputs: 5
    outputs: 256
    activation: relu
  - name: actor.1
    inputs: 256
    outputs: 400
    activation: relu
  - name: actor.2
    inputs: 400
    outputs: 400
    activation: relu
  - name: actor.3
    inputs: 400
    outputs: 400
    activation: relu
  - name: actor.4
    inputs: 400
    outputs: 400
    activation: relu
  - name: actor.5
    inputs: 400
    outputs: 2
    activation: none
  output: sigmoid
observation:
  features:
  - rho
  - eta_l
  - eta_f
  - V_l
  - V_f
  units:
  - 1/m
  - rad
  - rad
  - m/s
  - m/s
  offset:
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
action:
  names:
  - airspeed_mps
  - roll_rad
  low:
  - 2.0
  - -0.7853981633974483
  high:
  - 30.0
  - 0.7853981633974483
control_hz: 10.0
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
seed: 0
global_step: 400000
git_commit: a5c597ad76182a511ffe97a2be99cfc5c1784f4f
metrics:
  train_wall_s: 8926.7
  train_episodes: 405
  final_episode_return: -5417.360122952585
  mean_return_last_10: -4967.906975382399
  eval:
    scenarios:
    - scenario: circle_paper
      episodes: 8
      success_rate: 0.0
      range_rms_m: 331.9191909271151
      azimuth_rms_deg: 124.78483140639933
      elevation_rms_deg: 4.618519728693594e-10
      range_max_m: 643.0711210824743
      azimuth_max_deg: 179.97081530672185
      elevation_max_deg: 7.773449804490041e-09
      settling_time_s: null
      overshoot_pct: 0.0
      control_effort:
        roll_deg: 3.8231798137757266e-10
        airspeed_mps: 8.015196824170344e-10
      policy_step_us: null
      failures: 0
      mean_return: -5554.356775106182
      airspeed_clamp_fraction: 0.0
    overall:
      episodes: 8
      success_rate: 0.0
      range_rms_m: 331.9191909271151
      azimuth_rms_deg: 124.78483140639933
      elevation_rms_deg: 4.618519728693594e-10
      range_max_m: 643.0711210824743
      azimuth_max_deg: 179.97081530672185
      elevation_max_deg: 7.773449804490041e-09
      settling_time_s: null
      overshoot_pct: 0.0
      control_effort:
        roll_deg: 3.8231798137757266e-10
        airspeed_mps: 8.015196824170344e-10
      policy_step_us: null
      failures: 0
      mean_return: -5554.356775106182
    mean_return: -5554.356775106182
weights_sha256: 30356bd67ef4275a5b6277d21fad653f3e3ec13b894e47228d027eb2bd36aa65
