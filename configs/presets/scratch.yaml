# A policy learned from scratch: PPO (formation_bridge/learning/ppo.py) over 512 batched kinematic worlds.
# The actor maps the observation to the airspeed and roll setpoints; no guidance law in the
# action path, the loss or the data (the law appears only in comparisons: docs/learning.md).
name: scratch
description: PPO from scratch, no guidance law; all manoeuvres, EKF-level sensing, randomised autopilot response
env:
  scenarios: [circle_paper, circle_stacked, figure8, racetrack, speed_steps, spiral, random, random]
  obs_source: sensor
  sensor: estimate                       # the bridge feeds the policy EKF estimates (configs/sensors.yaml)
  # the set-point in the follower's own axes (pursuit is then linear in the features), the set-point
  # error in the leader's turning frame at two scales and its rate, the relative course,
  # the elevation error, airspeeds, rolls, the leader's climb and airspeed error (its intent), the last action
  observation: [sp_fwd_m, sp_right_m, e_along_5m, e_cross_5m, e_along_m, e_cross_m, e_along_rate, e_cross_rate,
                sin_dchi, cos_dchi,
                e_xi, dV, V_f_n, V_l_n, phi_l, phi_f, climb_l, V_err_l, prev_action]
  action: {roll_deg: 45.0}               # airspeed command range = the envelope's [min, max]
  # bounded costs in metres and degrees: a log pull that never vanishes out to the lost range, a fine
  # position term (5 m), fine azimuth and elevation terms (2.9 deg), the settle band as a bonus, command
  # smoothness; ending an episode early (1000 > 7.9 / (1 - gamma), proximity at contact included) never pays; a dense cost inside
  # 15 m of the leader (proximity): without it one circle_paper start in 20 ends in a collision
  reward: {position_log: 1.0, position_fine: 1.0, eta_fine: 0.3, xi_fine: 0.1, out_of_band: 0.5,
           proximity: 5.0, action_rate_sq: 0.1, terminal_penalty: 1000.0}
  altitude_mode: formation               # the vertical offset through the FC's altitude channel
  episode_steps: 600                     # 60 s (truncation bootstraps, so holding is learned past it)
  control_hz: 10                         # the bridge runs a policy at its control_hz; at 20 Hz one action moved the return too little to learn from
  collision_range_m: 3.0
  lost_range_m: 1500.0
ppo:
  actor_hidden: [64, 64]
  critic_hidden: [64, 64]
  activation: relu
  log_std_init: -0.5
  learning_rate: 3.0e-4
  anneal_lr: true
  total_steps: 8000000
  n_envs: 512
  num_steps: 16
  gamma: 0.99                            # a 10 s horizon at 10 Hz
  gae_lambda: 0.95
  num_minibatches: 4
  update_epochs: 4
  clip_coef: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  reward_scale: 0.02                     # returns O(1): -2.9 per step at worst beyond 15 m / (1 - gamma) * 0.02 = -5.8
  curriculum:
    - {until_fraction: 0.25, scenarios: [circle_paper, circle_stacked], start_range_m: [20, 60]}
    - {until_fraction: 1.0, scenarios: [circle_paper, circle_stacked, figure8, racetrack, speed_steps, spiral,
                                        random, random]}
  response: {roll_tau_s: [0.25, 0.6], roll_rate_max_deg_s: [40, 80], airspeed_tau_s: [1.2, 3.0],
             accel_max_mps2: [1.2, 3.0]}
  eval_every_iterations: 100
  eval_scenarios: [circle_paper, figure8]
  eval_episodes: 8
  eval_episode_steps: 2400
  torch_threads: 1
