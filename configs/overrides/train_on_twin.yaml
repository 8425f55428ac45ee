# Train a preset on the JSBSim 6-DOF twin instead of the kinematic lag model. policies/default is
#   formation-bridge train --preset default --config configs/overrides/train_on_twin.yaml --seed 0
# 160k steps in 4-9 min of training, 5-11 min for the whole command on the 2-core CI-class machine
# (near idle / with a JSBSim evaluation on the other core: BENCHMARKS.md, "Training"). One evaluation at the end, of 8 JSBSim episodes
# (each evaluation in the twin costs ~45 s per 8 episodes; it does not change the training).
env: {sim: jsbsim}
train: {eval_every_steps: 160000, eval_episodes: 8}
