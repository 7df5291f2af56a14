"""The contract's topics, named once: the array's input, the simulator's ground truth and
the FDI's outputs (relative names resolve in the node's namespace; /diagnostics is global,
as REP 107 has it). Every layer may import this module; it imports nothing."""

RATES_TOPIC = "imu_array/rates"  # sensor_msgs/JointState, one rate per gyro
TRUTH_TOPIC = "sim/truth"  # sensor_msgs/Imu, the true body rate (simulator)
FAULTS_TOPIC = "sim/faults"  # diagnostic_msgs/DiagnosticArray, the injected faults
IMU_TOPIC = "fdi/imu"  # sensor_msgs/Imu, the reconfigured body rate
DIAGNOSTICS_TOPIC = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
STATISTICS_TOPIC = "fdi/statistics"  # diagnostic_msgs/DiagnosticArray, the test statistics
FAULT_STATE_TOPIC = "fdi/fault_state"  # diagnostic_msgs/DiagnosticArray, latched: the fault state
