# Six single-axis gyros on the face normals of a dodecahedron (the paper's six-gyro array).
# Every pair of axes is 63.4 deg apart, all A_ii = 1/2 (eq. (5) holds).
# Noise: the paper's variance 1.55e-11 (deg/s)^2 per sample, in rad/s. No error priors:
# this file sets only the contract's shared parameters, and the FDI takes its defaults.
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
