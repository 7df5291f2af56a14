# Dodecahedron, bias step of 20 sigma (1.374e-6 rad/s) on gyro_3 at 1.25 s (the paper's
# fault time). Expected: gyro_3 isolated within 0.1 s.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5, gyro_6]
    sensor_axes: [0.85065080835204, 0.5257311121191336, 0.0,
                  0.5257311121191336, 0.0, 0.85065080835204,
                  0.0, 0.85065080835204, 0.5257311121191336,
                  0.85065080835204, -0.5257311121191336, 0.0,
                  0.0, 0.85065080835204, -0.5257311121191336,
                  -0.5257311121191336, 0.0, 0.85065080835204]
    noise_stddev: 6.871368e-08
    misalignment_stddev: 0.0
    scale_factor_stddev: 0.0
    bias_stddev: 0.0
    rate_hz: 200.0
    duration: 4.0
    seed: 2
    start_time: 1700000000.0
    motion: static
    fault_sensors: [gyro_3]
    fault_kinds: [bias]
    fault_starts: [1.25]
    fault_magnitudes: [1.3742736e-06]
