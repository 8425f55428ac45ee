"""What turns the relative state into setpoints: the estimator (EKF), the observations, the
guidance law and the policy's numpy inference. Runs on the companion computer: no torch, no
gymnasium."""
