# Five gyros on a cone, bias step of 20 sigma on gyro_2 at 1.25 s. Expected: gyro_2
# isolated.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5]
    sensor_axes: [0.816496580927269, 0.0, 0.577350269190272,
                  0.252311319355566, 0.776534393823592, 0.577350269190272,
                  -0.6605596098192, 0.479924648816277, 0.577350269190272,
                  -0.6605596098192, -0.479924648816276, 0.577350269190272,
                  0.252311319355566, -0.776534393823592, 0.577350269190272]
    noise_stddev: 6.871368e-08
    misalignment_stddev: 0.0
    scale_factor_stddev: 0.0
    bias_stddev: 0.0
    rate_hz: 200.0
    duration: 4.0
    seed: 4
    start_time: 1700000000.0
    motion: static
    fault_sensors: [gyro_2]
    fault_kinds: [bias]
    fault_starts: [1.25]
    fault_magnitudes: [1.3742736e-06]
