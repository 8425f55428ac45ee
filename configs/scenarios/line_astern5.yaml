# Line astern of five: a chain, each aircraft 30 m behind the one ahead of it and stepped down 5 deg
# (2.6 m below it), on the circle of circle_paper.
name: line_astern5
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 300, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
followers:
  - {name: trail1, follows: leader, formation: {range_m: 30, eta_l_deg: 180, xi_f_deg: 5},
     start: {range_m: [50, 90], eta_l_deg: [150, 210], xi_f_deg: [-5, 10], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: trail2, follows: trail1, formation: {range_m: 30, eta_l_deg: 180, xi_f_deg: 5},
     start: {range_m: [50, 90], eta_l_deg: [150, 210], xi_f_deg: [-5, 10], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: trail3, follows: trail2, formation: {range_m: 30, eta_l_deg: 180, xi_f_deg: 5},
     start: {range_m: [50, 90], eta_l_deg: [150, 210], xi_f_deg: [-5, 10], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
  - {name: trail4, follows: trail3, formation: {range_m: 30, eta_l_deg: 180, xi_f_deg: 5},
     start: {range_m: [50, 90], eta_l_deg: [150, 210], xi_f_deg: [-5, 10], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 90
steady_window_s: 60
