"""skewed_imu_fdi: fault detection, isolation and reconfiguration for skewed redundant gyros."""

__version__ = "0.1.0"
