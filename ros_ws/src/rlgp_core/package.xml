<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_core</name>
  <version>0.1.0</version>
  <description>Pure-Python core of R-LGP shared by the service, the planner and the simulator: errors, bounded input files, the robot model (pinocchio), the world model (coal geometries, no pybullet) and the benchmark scene generators. No rclpy, no message types.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pinocchio brings coal (its collision library) -->
  <exec_depend>pinocchio</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
