# Our controller: a residual TD3 policy on top of the virtual-point guidance law
# (formation_bridge/control/guidance.py). The applied action is the law's plus a learned correction of at
# most residual_scale (normalised units); the actor's last layer starts at zero, so training starts
# from the law's performance and only has to learn what the law gets wrong (lags, turn reversals,
# speed steps). Trained on every manoeuvre family and random manoeuvres, under EKF-level noise.
name: default
description: residual TD3 on the guidance law, all manoeuvres, noisy sensing
env:
  scenarios: [circle_paper, figure8, racetrack, speed_steps, spiral, circle_stacked, random, random]
  obs_source: sensor
  sensor: estimate                       # the bridge feeds the policy EKF estimates (configs/sensors.yaml)
  observation: [e_along_5m, e_cross_5m, e_along_m, e_cross_m, sin_dchi, cos_dchi, e_xi, dV, V_f_n,
                phi_l, phi_f, climb_l, prev_action]
  action: {roll_deg: 45.0, base: baseline, residual_scale: [0.05, 0.05]}   # +-0.4 m/s, +-2.3 deg of correction
  # (a +-1.2 m/s / +-6.8 deg residual, scale 0.15, trails the law with the leader's airspeed target
  # fed forward ~10x on the circles in two seeds; docs/learning.md)
  # bounded costs: fine position and azimuth terms dominate near the set-point; the log pull keeps
  # a gradient far away; ending an episode early (-500) never pays
  reward: {position_log: 1.0, position_fine: 1.0, eta_fine: 0.3, xi_fine: 0.1, action_rate_sq: 0.1,
           residual_sq: 2.0, terminal_penalty: 500.0}
  altitude_mode: formation               # the vertical offset through the FC's altitude channel
  episode_steps: 2400                    # 120 s at 20 Hz: most of an episode is spent in formation
  start_range_m: [40, 100]               # closer starts than the scenarios' 60-150 m: the base law closes in; the residual is for tracking
  control_hz: 20
  collision_range_m: 3.0
  lost_range_m: 1500.0
train:
  algorithm: td3
  actor_hidden: [128, 128]
  actor_output: tanh
  actor_zero_output: true                # start as the base law
  actor_anchor: true                     # and stay it at zero set-point error: the law is exact on a steady leader
  critic: mlp
  critic_hidden: [128, 128]
  actor_lr: 3.0e-5
  critic_lr: 3.0e-4
  gamma: 0.95
  tau: 0.005
  batch_size: 256
  buffer_size: 1000000
  total_steps: 160000                    # 10,000 steps of the 16 worlds
  n_envs: 16
  random_steps: 0                        # the base law already flies: explore around it
  learning_starts: 10000
  updates_per_step: 0.5
  exploration: gaussian
  exploration_sigma: [0.3]
  policy_delay: 2
  critic_warmup_updates: 20000           # the critic learns the base law's value before the actor moves
  target_noise: 0.2
  target_noise_clip: 0.5
  eval_every_steps: 80000
  eval_episodes: 16
  checkpoint_every_steps: 80000
  torch_threads: 1
