# A V of five on the circle of circle_paper: two wings of two, each aircraft 30 m behind and to the
# side (eta_l = 225 deg left, 135 deg right) of the one ahead of it, whose sensor it flies on.
# Each follower starts 50-90 m behind the aircraft it follows (docs/formations.md).
name: v5
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 300, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
followers:
  - {name: left1, follows: leader, formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0},
     start: {range_m: [50, 90], eta_l_deg: [195, 255], xi_f_deg: [-5, 5], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: left2, follows: left1, formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0},
     start: {range_m: [50, 90], eta_l_deg: [195, 255], xi_f_deg: [-5, 5], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: right1, follows: leader, formation: {range_m: 30, eta_l_deg: 135, xi_f_deg: 0},
     start: {range_m: [50, 90], eta_l_deg: [105, 165], xi_f_deg: [-5, 5], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: right2, follows: right1, formation: {range_m: 30, eta_l_deg: 135, xi_f_deg: 0},
     start: {range_m: [50, 90], eta_l_deg: [105, 165], xi_f_deg: [-5, 5], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 90
steady_window_s: 60
