<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fdi_ros</name>
  <version>0.1.0</version>
  <description>Fault detection and isolation by extended Kalman filter parameter estimation: replay, estimator and detector nodes</description>
  <maintainer email="dev@fdi-ros.local">fdi_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every import of fdi_ros at run time, by its rosdep key (checked against rosdep/python.yaml
       of ros/rosdistro, August 2026). Pip-only packages have python3-*-pip keys. -->
  <!-- ROS 2 packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- Python packages -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>  <!-- the figures of fdi eval (plots option) -->
  <exec_depend>python3-tqdm</exec_depend>        <!-- progress bars of fdi eval and calibrate -->
  <exec_depend>python3-numba</exec_depend>       <!-- the compiled EKF (backend auto/numba); numpy without it -->
  <exec_depend>python3-rosbags-pip</exec_depend> <!-- bags: replay, fdi eval, make-bags -->
  <!-- the 'mcap' pip package (replay storage check, the MCAP export of fdi eval) has no rosdep key of its
       own; the pip package behind the key mcap-ros2-support depends on it -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-filterpy-pip</test_depend> <!-- bench/ baseline, its smoke test -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
