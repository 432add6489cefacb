<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_planner</name>
  <version>0.1.0</version>
  <description>Logic-Geometric Programming planner of R-LGP: symbolic search guided by the reachability heuristic, switch and full-path optimisation, and the planner and executor nodes.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>rlgp_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <exec_depend>python3-numpy</exec_depend>

  <exec_depend>rlgp_core</exec_depend>
  <exec_depend>rlgp_ros_common</exec_depend>
  <exec_depend>rlgp_reachability_srv</exec_depend>
  <!-- the packaged default robot config and task domain (found through the ament index) -->
  <exec_depend>rlgp_description</exec_depend>
  <!-- The symbolic kinematics for CasADi are built from the pinocchio model (pinocchio brings coal). -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>casadi-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
