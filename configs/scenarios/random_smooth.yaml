# Randomised smooth manoeuvres: every interval is drawn anew each episode (banks up to
# 20 deg either way, airspeed 21-28 m/s, climbs up to 1 m/s), then the programme repeats.
name: random_smooth
duration_s: 300
control_hz: 20
leader:
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: [0, 360]}
  program:
    - {duration_s: [15, 40], airspeed_mps: [21, 28], roll_deg: [-20, 20], climb_mps: [-1, 1]}
    - {duration_s: [15, 40], airspeed_mps: [21, 28], roll_deg: [-20, 20], climb_mps: [-1, 1]}
    - {duration_s: [15, 40], airspeed_mps: [21, 28], roll_deg: [-20, 20], climb_mps: [-1, 1]}
    - {duration_s: [15, 40], airspeed_mps: [21, 28], roll_deg: [-20, 20], climb_mps: [-1, 1]}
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
