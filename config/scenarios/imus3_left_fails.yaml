# Three ordinary 3-axis IMUs (front, left, right), mounted apart, at 200, 250 and 400 Hz
# with 0.2 ms of stamp jitter and 1 % of their samples lost; 'left' fails as a unit (a
# bias of 20 sigma on every axis) at 2 s. One file for all: simulate and simulator_node
# (the scenario), imu_array_adapter (imu_*, epoch_rate_hz) and fdi_node or replay (the FDI:
# sensor_ids, sensor_axes and sensor_groups as imu_array_adapter --write-params wrote them).
/**:
  ros__parameters:
    sensor_ids: [front/x, front/y, front/z, left/x, left/y, left/z, right/x, right/y, right/z]
    sensor_axes: [1.0, 0.0, 0.0,
                  0.0, 1.0, 0.0,
                  0.0, 0.0, 1.0,
                  0.707106781187, 0.5, -0.5,
                  0.0, 0.707106781187, 0.707106781187,
                  0.707106781187, -0.5, 0.5,
                  0.0, 0.0, -1.0,
                  -0.707106781187, 0.707106781187, 0.0,
                  0.707106781187, 0.707106781187, 0.0]
    sensor_groups: [front, front, front, left, left, left, right, right, right]
    noise_stddev: 1.0e-3
    imu_names: [front, left, right]
    imu_orientations: [0.0, 0.0, 0.0, 1.0,
                       0.3535533905932738, 0.3535533905932738, 0.1464466094067262, 0.8535533905932737,
                       -0.2705980500730985, 0.6532814824381882, 0.2705980500730985, 0.6532814824381883]
    imu_topics: [imu/front/data, imu/left/data, imu/right/data]
    imu_rates: [200.0, 250.0, 400.0]
    imu_stamp_jitter: [2.0e-4]
    imu_dropout: [0.01]
    epoch_rate_hz: 200.0
    rate_hz: 2000.0
    duration: 4.0
    seed: 4
    start_time: 1700000000.0
    motion: sinusoid
    motion_amplitude: [0.5, 0.3, 0.2]
    motion_frequency: [0.4, 0.3, 0.2]
    fault_sensors: [left/x, left/y, left/z]
    fault_kinds: [bias, bias, bias]
    fault_starts: [2.0, 2.0, 2.0]
    fault_magnitudes: [0.02, 0.02, 0.02]
