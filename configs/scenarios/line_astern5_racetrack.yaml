# line_astern5 on a racetrack.
# The racetrack's turns are 250 m (not the pair's 120 m): a wing 42-64 m to the side of the leader's
# track flies a radius 42-64 m larger or smaller, and at 120 m the inner one would need 15.6 m/s (the
# airframe's least is 17.5 m/s). 30 s straights joined by 180-deg right turns, 24 m/s.
name: line_astern5_racetrack
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 30, airspeed_mps: 24}
    - {heading_change_deg: 180, airspeed_mps: 24, turn_radius_m: 250, direction: right}
    - {duration_s: 30, airspeed_mps: 24}
    - {heading_change_deg: 180, airspeed_mps: 24, turn_radius_m: 250, direction: right}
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
