<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_bringup_scripts</name>
  <version>0.1.0</version>
  <description>Bring-up of R-LGP: the pybullet stand-in HSR node, robot/world/task configuration, URDFs, demo and benchmark entry points and set-up scripts.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <!-- the recorder finds the message definitions through the ament index -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rlgp_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <exec_depend>rlgp_core</exec_depend>
  <exec_depend>rlgp_ros_common</exec_depend>
  <exec_depend>rlgp_reachability_srv</exec_depend>
  <exec_depend>rlgp_planner</exec_depend>
  <!-- the robot configs, worlds, task domain and bringup files (paths.py finds them through the ament index) -->
  <exec_depend>rlgp_description</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- The simulator sizes each motor's force from the pinocchio model's subtree masses. -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the demo's GIF (video.py); matplotlib needs it too -->
  <exec_depend>python3-pil</exec_depend>
  <!-- the demo's MP4 (video.py; Debian's python3-imageio uses the system's ffmpeg, pip's imageio-ffmpeg its own) -->
  <exec_depend>python3-imageio</exec_depend>
  <!-- ros2 launch on a full ROS 2 install (launch/rlgp.launch.py) -->
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
