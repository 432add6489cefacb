# R-LGP node suite on ROS 2 Jazzy (Ubuntu 24.04), for the robot's computer or a workstation.
# Build from the repository root (the build context; docker/Dockerfile.dockerignore keeps everything else out):
#   docker build -f docker/Dockerfile -t rlgp:jazzy .        or   docker compose -f docker/compose.yaml build
# Run one node:  docker run --rm --network host --ipc host -e RLGP_BRINGUP=real_hsr rlgp:jazzy executor
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

ENV RLGP_VENV=/opt/rlgp_venv \
    RLGP_WS=/opt/rlgp_ws
# The venv comes first on PATH: its python3 runs colcon, so the installed executables start with the venv's
# interpreter, and its pip3 is the one rosdep's pip installer calls.
ENV PATH=$RLGP_VENV/bin:$PATH \
    VIRTUAL_ENV=$RLGP_VENV

RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv \
    && rm -rf /var/lib/apt/lists/*

# Ubuntu 24.04's Python is externally managed (PEP 668): the PyPI-only dependencies go into a venv that still sees
# the ROS and apt Python packages (--system-site-packages), as the ROS 2 docs recommend, never into the system.
# Versions are the pins of rlgp_bringup_scripts/requirements.txt; rosdep then finds its pip keys (casadi-pip,
# python3-pybullet-pip) satisfied instead of installing the latest releases.
RUN python3 -m venv --system-site-packages "$RLGP_VENV" \
    && pip install --no-cache-dir casadi==3.8.2 pybullet==3.2.7

# The packages in the repository's own layout: three ament_python packages at the root; the interfaces, the core,
# the ROS helpers and the description in ros_ws/src.
COPY rlgp_reachability_srv $RLGP_WS/src/rlgp/rlgp_reachability_srv
COPY rlgp_planner $RLGP_WS/src/rlgp/rlgp_planner
COPY rlgp_bringup_scripts $RLGP_WS/src/rlgp/rlgp_bringup_scripts
COPY ros_ws/src/rlgp_interfaces $RLGP_WS/src/rlgp/ros_ws/src/rlgp_interfaces
COPY ros_ws/src/rlgp_core $RLGP_WS/src/rlgp/ros_ws/src/rlgp_core
COPY ros_ws/src/rlgp_ros_common $RLGP_WS/src/rlgp/ros_ws/src/rlgp_ros_common
COPY ros_ws/src/rlgp_description $RLGP_WS/src/rlgp/ros_ws/src/rlgp_description

WORKDIR $RLGP_WS
# Every other dependency (rclpy, message packages, pinocchio with coal, numpy, scipy, yaml, matplotlib) is a rosdep
# key of a package.xml. The base image's rosdep cache may be older than its apt index, hence the update.
RUN . "/opt/ros/$ROS_DISTRO/setup.bash" \
    && apt-get update \
    && rosdep update --rosdistro "$ROS_DISTRO" \
    && rosdep install --from-paths src --ignore-src -y --rosdistro "$ROS_DISTRO" \
    && rm -rf /var/lib/apt/lists/*

RUN . "/opt/ros/$ROS_DISTRO/setup.bash" \
    && python3 -m colcon build --base-paths src --event-handlers console_cohesion+ \
    && rm -rf build log

COPY --chmod=755 docker/entrypoint.sh /rlgp_entrypoint.sh
ENTRYPOINT ["/rlgp_entrypoint.sh"]
CMD ["bash"]
