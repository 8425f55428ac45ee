# Train a preset on the JSBSim 6-DOF twin instead of the kinematic lag model:
#   formation-bridge train --preset default --config configs/overrides/train_on_twin.yaml
# ~9 min of training for the default preset's 160k steps on a 2-core machine, ~10.5 min for the
# whole command (BENCHMARKS.md, "Beating the paper", session 6).
env: {sim: jsbsim}
