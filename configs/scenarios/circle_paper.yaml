# The seed paper's scenario: the leader on a planar circle at constant airspeed (paper Sec. IV).
# The paper gives neither the radius nor the airspeed nor the set-point; these are ours
# (docs/deviations.md): 24 m/s (our airframe's cruise; it stalls at 15 m/s), 200 m radius, the follower 30 m behind-left at eta_l = 225 deg.
name: circle_paper
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 300, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0}
follower_start:
  range_m: [60, 150]
  eta_l_deg: [0, 360]
  xi_f_deg: [-10, 10]
  airspeed_mps: [19, 29]
  course_offset_deg: [-30, 30]
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 90
steady_window_s: 60
