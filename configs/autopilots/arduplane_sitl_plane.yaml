# Autopilot response profile 'arduplane_sitl_plane' (formation_bridge.physics.autopilot_profile).
# Measured with scripts/sysid_autopilot.py; the model and the fit: formation_bridge/sim/sysid.py.
format_version: 1
name: arduplane_sitl_plane
measured_on:
  endpoint: tcp:127.0.0.1:5820
  autopilot: MAV_AUTOPILOT_ARDUPILOTMEGA MAV_TYPE_FIXED_WING 4.7.0 (type 0, git 2598e9d4)
  date_utc: '2026-12-22T07:15:49Z'
  parameters:
    AIRSPEED_MIN: 10.0
    AIRSPEED_MAX: 30.0
    AIRSPEED_CRUISE: 22.0
    ROLL_LIMIT_DEG: 65.0
    PTCH_LIM_MAX_DEG: 25.0
    PTCH_LIM_MIN_DEG: -20.0
    TECS_CLMB_MAX: 5.0
    TECS_SINK_MAX: 5.0
    TECS_SINK_MIN: 2.0
    TECS_TIME_CONST: 5.0
    RLL2SRV_TCONST: 0.25
    RLL2SRV_RMAX: 90.0
  notes: ArduPlane SITL built with ./waf configure --board sitl && ./waf plane, run as arduplane --model
    plane --speedup 1 -w -I 6 --defaults Tools/autotest/models/plane.parm; no wind; --takeoff-alt 100
    --airspeed 22 --airspeed-step 4
roll:
  delay_s: 0.162
  tau_s: 0.05551
  rate_max_deg_s: 88.91
  overshoot_pct: 17.52
  residual_rms_deg: 1.071
airspeed:
  tau_s: 0.4273
  accel_up_mps2: 0.513
  accel_down_mps2: 0.6576
  residual_rms_mps: 0.4386
altitude:
  tau_s: 4.668
  climb_tau_s: 1.932
  climb_rate_max_mps: 3.713
  sink_rate_max_mps: 3.705
  residual_rms_m: 0.4102
