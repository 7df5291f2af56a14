# The paper's section 5 on the five-gyro cone: misalignment 1 sigma 0.018 deg, scale factor
# 1 sigma 0.001, bias 1 sigma 0.00004 deg/s, noise variance 1.55e-11 (deg/s)^2, a static array
# (Earth rate), a bias step of 25 sigma on gyro_1 at 1.25 s (the paper's fault time). The paper
# gives no sample rate: 200 Hz here; its rate process noise (g variance 1.55e-11 (deg/s)^2 per
# step) is rate_process_noise = 6.87e-8 rad/s / sqrt(5 ms) = 9.72e-7 rad/s/sqrt(s).
# Expected: the compensation filter calibrates within about 1.5 s, gyro_1 is isolated within
# 0.1 s of the fault, and nothing else is detected.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5]
    sensor_axes: [0.816496580927269, 0.0, 0.577350269190272,
                  0.252311319355566, 0.776534393823592, 0.577350269190272,
                  -0.6605596098192, 0.479924648816277, 0.577350269190272,
                  -0.6605596098192, -0.479924648816276, 0.577350269190272,
                  0.252311319355566, -0.776534393823592, 0.577350269190272]
    noise_stddev: 6.871368e-08
    misalignment_stddev: 0.00031415927
    scale_factor_stddev: 0.001
    bias_stddev: 6.981317e-07
    rate_process_noise: 9.72e-07
    rate_hz: 200.0
    duration: 3.0
    start_time: 1700000000.0
    motion: static
    seed: 12
    fault_sensors: [gyro_1]
    fault_kinds: [bias]
    fault_starts: [1.25]
    fault_magnitudes: [1.7178420000000002e-06]
