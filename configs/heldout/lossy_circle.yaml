# Held out: no gain of the guidance law is tuned on it; it checks that the law generalises
# beyond the shipped scenarios (BENCHMARKS.md, "Held-out scenarios").
name: lossy_circle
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
  start: {altitude_m: 300, airspeed_mps: 24, course_deg: 0}
  program:
    - {duration_s: 240, airspeed_mps: 24, turn_radius_m: 200, direction: right, climb_mps: 0}
formation: {range_m: 30, eta_l_deg: 225, xi_f_deg: 0}
sensor: {sigma_rho: 0.01, sigma_eta_rad: 0.01, sigma_xi_rad: 0.01, sigma_v_mps: 0.1, rate_hz: 10, dropout_prob: 0.3, latency_s: 0.15}
wind: {north_mps: 0, east_mps: 0, down_mps: 0}
