# The seed paper's agent, reproduced as exactly as the paper allows (docs/deviations.md).
# Every value the paper leaves open is marked "open:" with the reason for our choice.
name: paper
description: DDPG as in the paper (Sec. III-IV), on its circular orbit
env:
  scenarios: [circle_paper]            # Sec. IV: the leader on a planar circular orbit
  obs_source: truth                    # the paper trains on ground truth; its noise test is an evaluation (eval --noise paper)
  observation: [rho, eta_l, eta_f, V_l, V_f]   # Sec. III-A: five inputs, raw units
  action: {airspeed_mps: [2.0, 30.0], roll_deg: 45.0}   # Sec. III-B: V_af^c in [2, 30] m/s, phi_f^c in [-45, 45] deg; the FC clamps to the envelope
  reward: {rho_sq: 1.0, eta_sq_unwrapped: 1.0}          # eq. (8), the azimuth difference unwrapped as typeset
  altitude_mode: formation             # open: the paper's 2D agent has no altitude channel; the FC holds the leader's plane
  episode_steps: 1000                  # Sec. IV: 1000 iterations per episode
  control_hz: 10                       # open: time step 0.1 s, so an episode (100 s) can close a 150 m start offset
  collision_range_m: 3.0               # open: termination; 3 m is about one wingspan (2.9 m)
  lost_range_m: 1500.0                 # open: termination when the leader is lost
train:
  algorithm: ddpg                      # the paper's algorithm
  actor_hidden: [256, 400, 400, 400, 400]   # Sec. III-B: FC 256, then four FC 400, ReLU between
  actor_output: sigmoid                # Sec. III-B: sigmoid, then a scaling layer (the env scales [-1, 1] per action)
  critic: paper                        # obs FC256-ReLU-FC400 + action FC400, added, ReLU, Q
  actor_lr: 1.0e-7                     # Sec. IV: best of the 25-combination grid
  critic_lr: 1.0e-5                    # Sec. IV: best of the 25-combination grid
  gamma: 0.99                          # open: MATLAB rlDDPGAgentOptions default DiscountFactor
  tau: 0.001                           # open: MATLAB default TargetSmoothFactor
  batch_size: 64                       # open: MATLAB default MiniBatchSize
  buffer_size: 1000000                 # open: large enough to keep all 400k transitions (Lillicrap et al. use 1e6)
  total_steps: 400000                  # Sec. IV: 400 episodes x 1000 steps
  n_envs: 1                            # one simulated pair, as in Simulink
  random_steps: 0                      # open: MATLAB acts with the policy plus noise from the first step
  learning_starts: 64                  # open: learn once the buffer holds one mini-batch (MATLAB's behaviour)
  updates_per_step: 1.0                # open: one gradient step per environment step (MATLAB default)
  exploration: ou                      # open: MATLAB's DDPG default noise is Ornstein-Uhlenbeck
  # MATLAB default OU: MeanAttractionConstant 0.15 and StandardDeviation 0.3 (action units) per unit
  # time, applied with Ts = 0.1 s: theta = 0.015 per step; sigma*sqrt(Ts) = 0.095 m/s and 0.095 rad,
  # i.e. 0.0068 and 0.121 in normalised units (airspeed half-range 14 m/s, roll half-range 0.785 rad).
  exploration_sigma: [0.0068, 0.121]
  ou_theta: 0.015
  eval_every_steps: 50000              # ours: a deterministic evaluation every 50 episodes
  eval_episodes: 8
  checkpoint_every_steps: 50000
  torch_threads: 2
