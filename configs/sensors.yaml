# Named relative-sensor profiles (formation_bridge/sensors.py explains every field).
# A scenario names one (`sensor: lidar`) or gives one inline.

none: {rate_hz: 20}

# The seed paper's noise test: sigma_rho = 0.01 on 1/r, sigma_eta = sigma_xi = 0.01 rad,
# sigma_V = 0.1 m/s on both airspeeds. sigma_r = 0.01 r^2: 9 m at r = 30 m.
paper: {sigma_rho: 0.01, sigma_eta_rad: 0.01, sigma_xi_rad: 0.01, sigma_v_mps: 0.1, rate_hz: 20}

# A LiDAR tracking the leader's centroid: range noise ~10 cm (centroid jitter dominates the
# ~3 cm point precision of automotive LiDARs), 0.2 deg angles, a 10 Hz scan, 50 ms latency
# and 5% of scans with no usable return.
lidar: {sigma_range_m: 0.10, sigma_eta_rad: 0.0035, sigma_xi_rad: 0.0035, sigma_v_mps: 0.1,
        dropout_prob: 0.05, latency_s: 0.05, rate_hz: 10}

# A stereo camera (baseline ~0.5 m): range error grows as r^2 (0.0005 on 1/r -> 0.45 m at 30 m),
# 0.1 deg angles, 15 Hz, 70 ms latency, 10% of frames lost.
stereo: {sigma_rho: 0.0005, sigma_eta_rad: 0.0017, sigma_xi_rad: 0.0017, sigma_v_mps: 0.1,
         dropout_prob: 0.10, latency_s: 0.07, rate_hz: 15}

# What the relative-state EKF delivers from the `paper` or `lidar` sensor (docs/estimator.md:
# ~0.3 m range, ~0.1-0.2 deg angles): the observation noise for training policies that the
# bridge will feed with EKF estimates rather than raw measurements.
estimate: {sigma_range_m: 0.3, sigma_eta_rad: 0.003, sigma_xi_rad: 0.003, sigma_v_mps: 0.1, rate_hz: 20}
