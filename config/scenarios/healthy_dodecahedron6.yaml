# Healthy run of the six-gyro dodecahedron: static array (Earth rate), no errors, 4 s at
# 200 Hz. Nothing may be detected.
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
    seed: 1
    start_time: 1700000000.0
    motion: static
