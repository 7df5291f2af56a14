# The paper's case (e): gyro_1 and gyro_4 fail together at 1.25 s, bias steps of 40 and 32
# sigma. MVT isolates the pair; GLT's single-fault rule names gyro_2 or gyro_6. (Equal magnitudes on
# this array are truly ambiguous: the pair {gyro_2, gyro_6} explains them as well.)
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
    seed: 3
    start_time: 1700000000.0
    motion: static
    fault_sensors: [gyro_1, gyro_4]
    fault_kinds: [bias, bias]
    fault_starts: [1.25, 1.25]
    fault_magnitudes: [2.7485472e-06, 2.19883776e-06]
