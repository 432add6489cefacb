# R-LGP in containers (image built from docker/Dockerfile). From the repository root:
#   docker compose -f docker/compose.yaml --profile workstation up    simulator + service + planner + executor
#   docker compose -f docker/compose.yaml --profile robot up          service + planner + executor, on the HSR's PC
# Split over two machines: on the workstation `... --profile robot up reachability_service planner`, on the robot
# `... --profile robot up executor`, with the same ROS_DOMAIN_ID and RMW_IMPLEMENTATION (docs/ON_A_ROBOT.md).
# Set ROS_DOMAIN_ID to the robot's (default 0); nodes of both profiles stop on SIGINT, as on Ctrl-C.
name: rlgp

x-node: &node
  image: rlgp:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  # DDS discovers peers by multicast on the host's interfaces, where the robot's controllers are
  network_mode: host
  # Fast DDS moves data between processes of one host through shared memory, which separate IPC namespaces break
  ipc: host
  init: true
  stop_signal: SIGINT
  volumes:
    - rlgp_cache:/root/.cache/rlgp   # graph cache (cache_dir) and snapshots survive the containers

x-robot-environment: &robot-environment
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  RMW_IMPLEMENTATION: ${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
  ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET   # a workstation on the robot's network must see the nodes
  RLGP_BRINGUP: real_hsr

x-workstation-environment: &workstation-environment
  ROS_DOMAIN_ID: ${ROS_DOMAIN_ID:-0}
  RMW_IMPLEMENTATION: ${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # a simulated robot must not meet a real one on the network
  RLGP_BRINGUP: sim_hsr

services:
  # robot profile: real_hsr.yaml, the HSR's own controllers
  reachability_service:
    <<: *node
    profiles: [robot]
    environment: *robot-environment
    command: [reachability_service]
  planner:
    <<: *node
    profiles: [robot]
    environment: *robot-environment
    command: [planner]
  executor:
    <<: *node
    profiles: [robot]
    environment: *robot-environment
    command: [executor]

  # workstation profile: sim_hsr.yaml, the pybullet stand-in HSR
  sim_robot:
    <<: *node
    profiles: [workstation]
    environment: *workstation-environment
    command: [sim_robot]
  sim_reachability_service:
    <<: *node
    profiles: [workstation]
    environment: *workstation-environment
    command: [reachability_service]
  sim_planner:
    <<: *node
    profiles: [workstation]
    environment: *workstation-environment
    command: [planner]
  sim_executor:
    <<: *node
    profiles: [workstation]
    environment: *workstation-environment
    command: [executor]

volumes:
  rlgp_cache:
