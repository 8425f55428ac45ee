# Inner-loop autopilot gains for the Aerosonde JSBSim model (formation_bridge.sim.autopilot.Gains;
# every field is documented there). Surface commands are normalised to [-1, 1]; angles in rad.
# Surface gains apply at speed_scaling_mps and scale with (speed_scaling_mps / V)^2.
# Tuned with formation_bridge.sim.aircraft_check (docs/airframe.md has the measured responses).
speed_scaling_mps: 20.0
# roll hold -> aileron
kp_roll: 5.0            # aileron per rad of roll error
ki_roll: 0.6            # aileron per rad*s of roll error; 0.3 left 0.5 deg of steady error in long turns, 1.0 settles a roll step in 2.01 s
kd_roll: 0.6            # aileron per rad/s of roll rate
roll_int_max: 0.3       # |aileron| from the integrator
# altitude -> climb rate -> flight-path angle -> pitch
k_alt_per_s: 0.4        # climb-rate command (m/s) per m of altitude error
kp_gamma: 1.0           # pitch (rad) per rad of flight-path error
ki_gamma_per_s: 0.8     # pitch-integrator rate per rad of flight-path error (learns trim alpha)
theta_int_init_rad: 0.1 # trim alpha guess
theta_max_rad: 0.45     # pitch command limit
# pitch hold -> elevator
kp_pitch: 3.0           # elevator per rad of pitch error
kd_pitch: 0.6           # elevator per rad/s of pitch rate (short-period damping)
k_turn_elevator: 0.35   # nose-up elevator per unit of (1/cos(phi) - 1)
# airspeed -> throttle
kp_speed: 0.3           # throttle per m/s
ki_speed_per_s: 0.15    # throttle-integrator rate per m/s
throttle_init: 0.2      # trim throttle guess
# coordination -> rudder
k_ay: 0.05              # rudder per m/s^2 of lateral specific force
ki_ay_per_s: 0.3        # rudder-integrator rate per m/s^2
kd_yaw: 0.3             # rudder per rad/s of yaw rate above the coordinated-turn rate
rudder_int_max: 0.8     # |rudder| from the integrator
