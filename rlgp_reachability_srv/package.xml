<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_reachability_srv</name>
  <version>0.1.0</version>
  <description>Geometric layer of R-LGP: robot and world models, constrained IK, the sampling-based reachability graph with its solution library, and the reachability service node.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rlgp_interfaces</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <exec_depend>rlgp_core</exec_depend>
  <exec_depend>rlgp_ros_common</exec_depend>
  <!-- the packaged default robot config and world (found through the ament index) -->
  <exec_depend>rlgp_description</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
