# Autopilot response profile 'formation_bridge_fc' (formation_bridge.physics.autopilot_profile).
# Measured with scripts/sysid_autopilot.py; the model and the fit: formation_bridge/sim/sysid.py.
format_version: 1
name: formation_bridge_fc
measured_on:
  endpoint: udpout:127.0.0.1:14661
  autopilot: MAV_AUTOPILOT_ARDUPILOTMEGA MAV_TYPE_FIXED_WING; no AUTOPILOT_VERSION
  date_utc: '2026-12-22T07:11:23Z'
  parameters: {}
  notes: 'our simulated FC: python -m formation_bridge.sim.flight_controller --duration 600 --follower-port 14661 (JSBSim
    aerosonde behind formation_bridge.sim.autopilot, lockstep driven by the tool); --airspeed 22 --airspeed-step
    4'
roll:
  delay_s: 0.05
  tau_s: 0.09383
  rate_max_deg_s: 132.1
  overshoot_pct: 2.987
  residual_rms_deg: 0.6841
airspeed:
  tau_s: 0.4888
  accel_up_mps2: 2.373
  accel_down_mps2: 0.6854
  residual_rms_mps: 0.1839
altitude:
  tau_s: 2.864
  climb_tau_s: 0.8344
  climb_rate_max_mps: 3.336
  sink_rate_max_mps: 4.478
  residual_rms_m: 0.5062
