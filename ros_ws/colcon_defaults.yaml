# Read by colcon when it runs in ros_ws/. Three ament_python packages live at the repository root ('..'), the
# interfaces, the core, the ROS helpers and the description in src/. colcon skips hidden folders (.venv, .git) and
# folders holding a COLCON_IGNORE marker (its own build/, install/ and log/).
# Plain install, never symlink: switching between the two on one build/ folder fails.
build:
  base-paths: ['..', 'src']
  symlink-install: false
list:
  base-paths: ['..', 'src']
graph:
  base-paths: ['..', 'src']
info:
  base-paths: ['..', 'src']
test:
  base-paths: ['..', 'src']
