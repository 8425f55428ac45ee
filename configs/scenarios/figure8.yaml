# Figure-8: a full right orbit then a full left orbit, 150 m radius (21 deg of bank at 24 m/s).
# The follower must swap sides of the turn every 39 s.
name: figure8
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 90}
  program:
    - {heading_change_deg: 360, airspeed_mps: 24, turn_radius_m: 150, direction: right}
    - {heading_change_deg: 360, airspeed_mps: 24, turn_radius_m: 150, direction: left}
formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0}
follower_start:
  range_m: [60, 150]
  eta_l_deg: [0, 360]
  xi_f_deg: [-10, 10]
  airspeed_mps: [19, 29]
  course_offset_deg: [-30, 30]
sensor: paper
settle_by_s: 90
steady_window_s: 60
