"""Pure-Python core of R-LGP: errors, input files, robot model, world model, scene generators (no ROS, no pybullet)."""
