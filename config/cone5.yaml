# Five single-axis gyros evenly spaced on a cone about z, half angle 54.74 deg (the paper's
# five-gyro array). All A_ii = 3/5. Noise as in dodecahedron6.yaml; no error priors.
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
