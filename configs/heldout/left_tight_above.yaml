# Held out: no gain of the guidance law is tuned on it; it checks that the law generalises
# beyond the shipped scenarios (BENCHMARKS.md, "Held-out scenarios").
name: left_tight_above
duration_s: 240
control_hz: 20
follower_start:
  range_m: [60, 150]
  eta_l_deg: [0, 360]
  xi_f_deg: [-10, 10]
  airspeed_mps: [19, 29]
  course_offset_deg: [-30, 30]
settle_by_s: 90
steady_window_s: 60
leader:
  start: {altitude_m: 300, airspeed_mps: 22, course_deg: 90}
  program:
    - {duration_s: 240, airspeed_mps: 22, turn_radius_m: 130, direction: left, climb_mps: 0}
formation: {range_m: 25, eta_l_deg: 140, xi_f_deg: -12}
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
