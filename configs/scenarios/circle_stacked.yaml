# 3D formation on the paper's circle: the follower holds 10 deg below the leader's
# horizontal plane (xi_f = +10 deg: leader above), 40 m out at eta_l = 200 deg.
name: circle_stacked
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 300, airspeed_mps: 24, turn_radius_m: 200, direction: right}
formation: {range_m: 40, eta_l_deg: 200, xi_f_deg: 10}
follower_start:
  range_m: [60, 150]
  eta_l_deg: [0, 360]
  xi_f_deg: [-10, 10]
  airspeed_mps: [19, 29]
  course_offset_deg: [-30, 30]
sensor: paper
settle_by_s: 90
steady_window_s: 60
