# Airspeed steps on a wide left orbit: 24 -> 28 -> 20 -> 26 m/s every 45 s.
name: speed_steps
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 45, airspeed_mps: 24, turn_radius_m: 250, direction: left}
    - {duration_s: 45, airspeed_mps: 28, turn_radius_m: 250, direction: left}
    - {duration_s: 45, airspeed_mps: 20, turn_radius_m: 250, direction: left}
    - {duration_s: 45, airspeed_mps: 26, turn_radius_m: 250, direction: left}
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
