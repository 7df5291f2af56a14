# A robot that sits still at power-up, then drives off: the dodecahedron still for 3 s
# (Earth rate only: misalignment and scale factor are unobservable), then turning at a few
# tenths of rad/s. Noise 1e-4 rad/s at 200 Hz, misalignment 10 times the paper's (3.14e-3
# rad), scale factor 0.001, biases of 5 sigma; a 20 sigma bias step on gyro_4 at 8 s. The
# FDI calibrates while still, widens its tests at the first turn (no alarm, the summary
# diagnostic says "less sensitive") and isolates the step.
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
    rate_hz: 200.0
    duration: 12.0
    start_time: 1700000000.0
    motion: sinusoid
    motion_start: 3.0
    motion_amplitude: [0.3, 0.2, 0.1]
    motion_frequency: [0.3, 0.5, 0.7]
    motion_phase: [0.0, 1.0, 2.0]
    seed: 31
    fault_sensors: [gyro_4]
    fault_kinds: [bias]
    fault_starts: [8.0]
    fault_magnitudes: [0.002]
