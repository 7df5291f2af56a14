# A maneuvering robot on the cone: sinusoidal rates of 0.5 to 2 rad/s, tactical-grade
# gyros (noise 1e-5 rad/s per sample at 200 Hz), misalignment 10 times the paper's (1 sigma
# 0.18 deg = 3.14e-3 rad), scale factor 0.001, biases of 3 sigma; a bias step of 25 sigma on
# gyro_4 at 20 s. Uncompensated, the errors put up to 2 rad/s x 3e-3 = 6e-3 rad/s (600 sigma)
# into parity. The FDI defaults (rate_process_noise 10 rad/s/sqrt(s)) suit this motion.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5]
    sensor_axes: [0.816496580927269, 0.0, 0.577350269190272,
                  0.252311319355566, 0.776534393823592, 0.577350269190272,
                  -0.6605596098192, 0.479924648816277, 0.577350269190272,
                  -0.6605596098192, -0.479924648816276, 0.577350269190272,
                  0.252311319355566, -0.776534393823592, 0.577350269190272]
    noise_stddev: 1e-05
    misalignment_stddev: 0.0031415927
    scale_factor_stddev: 0.001
    bias_stddev: 3.0000000000000004e-05
    rate_hz: 200.0
    duration: 30.0
    start_time: 1700000000.0
    motion: sinusoid
    motion_amplitude: [2.0, 1.0, 0.5]
    motion_frequency: [0.3, 0.5, 0.7]
    motion_phase: [0.0, 1.0, 2.0]
    seed: 22
    fault_sensors: [gyro_4]
    fault_kinds: [bias]
    fault_starts: [20.0]
    fault_magnitudes: [0.00025]
