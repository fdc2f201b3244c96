<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>matter_transport</name>
  <version>0.1.0</version>
  <description>
    Open-loop ROS 2 control stack for multi-legged robots that transport matter on rugose
    terrain (Chong et al., Science 2023): gait node, MIT-mode CAN driver, pybullet bridge,
    MCAP recorder and offline bac analysis.
  </description>
  <maintainer email="maintainers@matter-transport.example.com">matter_transport developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the launch files in launch/ -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- mcap and zstandard (imported by mt_robot.bag) have no rosdep key, neither as a
       system package nor via pip: pip installs both as dependencies of mcap-ros2-support
       (mcap-ros2-support requires mcap, mcap requires zstandard). requirements.txt pins
       all three for the pip install path. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- CDR (de)serialization of the analysis (mt_robot.analysis.decode) and the bag bench -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
