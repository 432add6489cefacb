<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rlgp_description</name>
  <version>0.1.0</version>
  <description>Data of R-LGP, installed to share/rlgp_description: the HSR URDF, robot configs, worlds, the task domain and the bringup parameter files.</description>
  <maintainer email="rlgp-dev@example.com">R-LGP developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
