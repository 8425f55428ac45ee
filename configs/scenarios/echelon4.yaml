# A left echelon of four: each aircraft 30 m behind-left (eta_l = 225 deg) of the one ahead of it, a
# chain of three on the circle of circle_paper, outside the right turn (the last one flies a 264 m
# radius at 31.7 m/s; inside it, it would need 16.3 m/s, below the airframe's least 17.5 m/s).
name: echelon4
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
  - {name: left3, follows: left2, formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0},
     start: {range_m: [50, 90], eta_l_deg: [195, 255], xi_f_deg: [-5, 5], airspeed_mps: [21, 27], course_offset_deg: [-20, 20]}}
sensor: paper
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
settle_by_s: 90
steady_window_s: 60
