# Racetrack: 30 s straights joined by 180-deg right turns of 120 m radius (26 deg of bank at 24 m/s).
name: racetrack
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 30, airspeed_mps: 24}
    - {heading_change_deg: 180, airspeed_mps: 24, turn_radius_m: 120, direction: right}
    - {duration_s: 30, airspeed_mps: 24}
    - {heading_change_deg: 180, airspeed_mps: 24, turn_radius_m: 120, direction: right}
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
