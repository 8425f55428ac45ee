"""The simulated world: the batched kinematic world, the JSBSim 6-DOF aircraft with its
autopilot and the twin, the simulated flight controllers that speak MAVLink, and the world
around an external follower."""
