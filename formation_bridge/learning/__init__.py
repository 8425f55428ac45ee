"""Training and scoring: the Gymnasium env, the rewards, the trainer (torch), the sweep and
the evaluation."""
