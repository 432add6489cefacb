<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_ros_common</name>
  <version>0.1.0</version>
  <description>ROS 2 helpers every R-LGP node uses: the node runner and its CallbackPool executor, declared parameters, the packaged default files (found in rlgp_description's share folder) and message conversions.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- the packaged default files: found through the ament index, not imported -->
  <exec_depend>rlgp_description</exec_depend>
  <exec_depend>rlgp_core</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
