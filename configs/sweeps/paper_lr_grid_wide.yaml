# A wider learning-rate grid than the paper's (1e-5 ... 1e-2 for actor and critic) on the paper
# preset: its networks, five observations, reward (8) and DDPG. Each trial is cut to 10 episodes
# of 1000 steps and scored by a deterministic evaluation of its final actor (8 episodes of
# circle_paper, the return in the paper's units); the best pair trains policies/paper_tuned.
preset: paper
study_name: paper-lr-grid-wide
objective: eval_return
grid:
  train.actor_lr: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
  train.critic_lr: [1.0e-5, 1.0e-4, 1.0e-3, 1.0e-2]
overrides:
  train: {total_steps: 10000, eval_every_steps: 10000, checkpoint_every_steps: 10000, torch_threads: 1}
seed: 0
