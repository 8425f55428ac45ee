# Climbing then descending spiral: two right orbits of 200 m radius climbing at 2 m/s,
# then two descending at 2 m/s (flight-path angle +-4.8 deg at 24 m/s).
name: spiral
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {heading_change_deg: 720, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 2}
    - {heading_change_deg: 720, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: -2}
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
