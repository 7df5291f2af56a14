# The live demo's run (./run live): the paper's case (e) as in double_fault_dodecahedron6.yaml
# (gyro_1 and gyro_4 fail together, bias steps of 40 and 32 sigma), over 8 s with the fault at
# 3 s, so that the nodes have settled and the healthy stretch before the fault is long.
# simulator_node and fdi_node both read this file (/**); so can simulate and replay.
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
    duration: 8.0
    seed: 3
    motion: static
    fault_sensors: [gyro_1, gyro_4]
    fault_kinds: [bias, bias]
    fault_starts: [3.0, 3.0]
    fault_magnitudes: [2.7485472e-06, 2.19883776e-06]
