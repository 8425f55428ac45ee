# Aerosonde-class small UAV (Beard & McLain, "Small Unmanned Aircraft", 2012, Appendix E);
# JSBSim model aerosonde.xml in this folder.
# envelope: measured on the JSBSim model by `formation-bridge aircraft aerosonde`
# (formation_bridge.sim.aircraft_check; docs/airframe.md): 1-g stall 15.14 m/s (CL_max 1.764 at
# alpha 23.7 deg), steady level flight 17.5-36.6 m/s (36.6 = full throttle), level turns held
# at 45 deg from 18 m/s. Command range: 17.5 m/s (slowest steady level flight, > 1.1 x stall)
# to 34 m/s (throttle 0.69 in level flight: keeps a climb reserve).
# response: kinematic stand-in of the closed-loop autopilot (formation_bridge.sim.kinematic),
# fitted to the JSBSim twin by scripts/calibrate_kinematic.py: per channel, a grid search
# on 30 s open-loop replays of roll steps, turns, airspeed and altitude steps
# (docs/calibration.md has the method and the divergence before/after).
name: aerosonde
jsbsim_model: aerosonde
envelope:
  stall_mps: 15.1
  airspeed_min_mps: 17.5
  airspeed_max_mps: 34.0
  roll_limit_deg: 45.0
  load_factor_max: 2.0
  stall_margin: 1.1
  climb_rate_max_mps: 4.0
  sink_rate_max_mps: 4.0
  alpha_stall_deg: 23.7
response:
  # fitted to the roll of both aircraft: RMS residual 0.583 deg
  roll_tau_s: 0.136
  roll_rate_max_deg_s: 90.2
  # fitted to the airspeed of both aircraft: RMS residual 0.717 m/s
  airspeed_tau_s: 2.12
  accel_max_mps2: 1.15
  # fitted to the follower altitude: RMS residual 0.451 m
  climb_tau_s: 0.367
  altitude_gain_per_s: 0.405
