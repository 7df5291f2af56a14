# The dodecahedron carried by a real drone's flight: the angular velocity of the AR.Drone
# recording (still for 6 s, flown, a flip to 7 rad/s near 36-40 s, still stretches between;
# see bags/real/PROVENANCE.md). Noise 1e-4 rad/s at 200 Hz, misalignment 10 times the
# paper's, biases of 5 sigma; a 20 sigma bias step on gyro_5 at 37 s, during the flip. The
# bag path is relative to this file: the recording ships in bags/real/ of the repository
# and in the installed share/skewed_imu_fdi/bags/real/.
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
    duration: 60.0
    start_time: 1700000000.0
    motion: recording
    motion_bag: ../../bags/real/ros1_imu/ardrone_imu.bag
    seed: 33
    fault_sensors: [gyro_5]
    fault_kinds: [bias]
    fault_starts: [37.0]
    fault_magnitudes: [0.002]
