# Half an hour of maneuvering with drifting biases: a random walk of 2e-6 rad/s/sqrt(s) on
# every gyro (bias instability; after 30 min each bias has moved by about 8.5e-5 rad/s, close
# to one sigma), and bias_random_walk set to match so that the compensation filter keeps
# tracking it. Noise 1e-4 rad/s at 200 Hz, misalignment 10 times the paper's, biases of
# 5 sigma; a ramp of 5 sigma per second on gyro_3 from 20 min, far faster than the drift
# model (see the README's drift boundary): isolated, not learned.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5, gyro_6]
    sensor_axes: [0.85065080835204, 0.5257311121191336, 0.0,
                  0.5257311121191336, 0.0, 0.85065080835204,
                  0.0, 0.85065080835204, 0.5257311121191336,
                  0.85065080835204, -0.5257311121191336, 0.0,
                  0.0, 0.85065080835204, -0.5257311121191336,
                  -0.5257311121191336, 0.0, 0.85065080835204]
    noise_stddev: 0.0001
    misalignment_stddev: 0.0031415927
    scale_factor_stddev: 0.001
    bias_stddev: 0.0005
    bias_random_walk: 2.0e-06
    rate_hz: 200.0
    duration: 1800.0
    start_time: 1700000000.0
    motion: sinusoid
    motion_amplitude: [0.5, 0.3, 0.2]
    motion_frequency: [0.3, 0.5, 0.7]
    motion_phase: [0.0, 1.0, 2.0]
    seed: 32
    fault_sensors: [gyro_3]
    fault_kinds: [ramp]
    fault_starts: [1200.0]
    fault_magnitudes: [0.0005]
