# The dodecahedron carried by the hand-held motion of a real IMU recording (SparkFun Razor,
# rates up to about 40 rad/s, see bags/real/PROVENANCE.md), looped; errors as in
# maneuvering_dodecahedron6.yaml; a bias step of 25 sigma on gyro_5 at 20 s. The bag path is
# relative to this file: the recording ships in bags/real/ of the repository and in the
# installed share/skewed_imu_fdi/bags/real/, so the file runs from either.
/**:
  ros__parameters:
    sensor_ids: [gyro_1, gyro_2, gyro_3, gyro_4, gyro_5, gyro_6]
    sensor_axes: [0.85065080835204, 0.5257311121191336, 0.0,
                  0.5257311121191336, 0.0, 0.85065080835204,
                  0.0, 0.85065080835204, 0.5257311121191336,
                  0.85065080835204, -0.5257311121191336, 0.0,
                  0.0, 0.85065080835204, -0.5257311121191336,
                  -0.5257311121191336, 0.0, 0.85065080835204]
    noise_stddev: 1e-05
    misalignment_stddev: 0.0031415927
    scale_factor_stddev: 0.001
    bias_stddev: 3.0000000000000004e-05
    rate_hz: 200.0
    duration: 25.0
    start_time: 1700000000.0
    motion: recording
    motion_bag: ../../bags/real/ros1_imu/sparkfun_razor.bag
    seed: 23
    fault_sensors: [gyro_5]
    fault_kinds: [bias]
    fault_starts: [20.0]
    fault_magnitudes: [0.00025]
