<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rl_attack_control</name>
  <version>0.1.0</version>
  <description>
    Online actor-critic-adversary learning of a tracking controller for a plant under
    adversarial attack (Rahimi and Ziaei, ICRoM 2022, corrected and extended), as a ROS 2
    node suite: plant, controller, man-in-the-middle attacker, MCAP recorder and replay.
  </description>
  <maintainer email="maintainers@rl-attack-control.invalid">rl_attack_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>rosidl_runtime_py</exec_depend>
  <!-- mcap (the MCAP writer/reader, PyPI) has no rosdep key: pip install mcap (README) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- dask, distributed and pyarrow (studies, PyPI) have no rosdep key: pip install them -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
