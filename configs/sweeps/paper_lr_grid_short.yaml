# The paper's 5 x 5 learning-rate grid (Sec. IV: 1e-6 ... 1e-10 for actor and critic) on the
# paper preset, with each trial cut to 20 episodes of 1000 steps (the sweep prints each trial's
# score and its ETA as it goes). Without --config, `sweep` runs the same grid at the paper's
# full 400 episodes per trial.
preset: paper
study_name: paper-lr-grid-short
objective: mean_return_last_10
grid:
  train.actor_lr: [1.0e-6, 1.0e-7, 1.0e-8, 1.0e-9, 1.0e-10]
  train.critic_lr: [1.0e-6, 1.0e-7, 1.0e-8, 1.0e-9, 1.0e-10]
overrides:
  train: {total_steps: 20000, eval_every_steps: 20000, checkpoint_every_steps: 20000}
seed: 0
