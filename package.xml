<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>skewed_imu_fdi</name>
  <version>0.1.0</version>
  <description>
    Fault detection, isolation and reconfiguration for redundant skewed gyro arrays
    (parity-space GLT and mean-value tests, compensation filtering, replay of rosbag2 bags).
  </description>
  <maintainer email="skewed_imu_fdi@users.noreply.github.com">skewed_imu_fdi developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- Python packages with rosdep keys in ros/rosdistro (apt on Ubuntu) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- a key of rosdep/skewed_imu_fdi.yaml (not in ros/rosdistro; README "The ROS way") -->
  <exec_depend>python3-mcap-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>lifecycle_msgs</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Dask: evaluate and campaign take a cluster with scheduler only (optional at run time) -->
  <test_depend>python3-distributed</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
