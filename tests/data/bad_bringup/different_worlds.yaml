# Broken on purpose (tests/test_deployment.py): the simulator shows another world than the reachability service's
reachability_service:
  ros__parameters:
    robot_config: robots/hsrb.yaml
    # the room the robot works in: measure the furniture into a world file like this one
    world_file: worlds/pick_and_place.yaml
    cache_dir: ~/.cache/rlgp/graph_cache   # graphs persist across restarts (keyed by robot, world and parameters)
    frame_id: odom                         # markers are drawn in the odometry frame (odom -> base_footprint)
    n_nodes: 200
    k: 10
    w_x: 1.0
    w_q: 0.3
    w_c: 1.0
    interpolation_steps: 20
    seed: 0

planner:
  ros__parameters:
    robot_config: robots/hsrb.yaml
    domain_file: tasks/domain.pddl                # the world of each task comes with its goal
    reachability_service: reachability_service    # the service node; relative, so a namespace moves both
    heuristic: reachability
    time_budget: 60.0          # s per plan
    seed: 0
    service_timeout: 30.0      # s per reachability query
    service_wait: 5.0          # s to wait for the service to appear
    frame_id: odom             # of the plan's trajectory and markers
    # Limits Toyota's own planners use on the HSR (HSR_FACTS.md); the validator refuses values above the hardware
    # maxima (URDF). Resolving folds them into the robot config every node reads: lower them for first trials.
    velocity_limits:       # m/s for odom_x, odom_y, arm_lift_joint; rad/s otherwise
      odom_x: 0.2
      odom_y: 0.2
      odom_t: 1.0
      arm_lift_joint: 0.15
      arm_flex_joint: 1.0
      arm_roll_joint: 1.0
      wrist_flex_joint: 1.0
      wrist_roll_joint: 1.0
    acceleration_limits:   # m/s^2, rad/s^2
      odom_x: 0.05
      odom_y: 0.05
      odom_t: 1.0
      arm_lift_joint: 0.15
      arm_flex_joint: 1.0
      arm_roll_joint: 1.0
      wrist_flex_joint: 1.0
      wrist_roll_joint: 1.0

executor:
  ros__parameters:
    base_topic: /omni_base_controller/joint_trajectory
    arm_topic: /arm_trajectory_controller/joint_trajectory
    gripper_topic: /gripper_controller/joint_trajectory
    joint_states_topic: /joint_states
    odom_topic: /omni_base_controller/wheel_odom   # the base controller's own odometry, 50 Hz on the robot
    base_joints: [odom_x, odom_y, odom_t]
    arm_joints: [arm_lift_joint, arm_flex_joint, arm_roll_joint, wrist_flex_joint, wrist_roll_joint]
    gripper_joint: hand_motor_joint
    max_base_error: 0.15       # m: abort when the base is further than this from the plan
    max_yaw_error: 0.3         # rad
    max_arm_error: 0.25        # rad (m for arm_lift_joint)
    joint_state_timeout: 0.5   # s: abort when /joint_states or odometry is older (the robot publishes at 100 Hz)
    start_delay: 0.5           # s between sending the three trajectories and their common start stamp
    timeout_margin: 10.0       # s after the plan's duration before execution counts as timed out
    feedback_rate: 10.0        # Hz of action feedback and tracking checks
    check_gripper: false       # a gripper closed on an object cannot reach its command

sim_robot:
  ros__parameters:
    robot_config: robots/hsrb.yaml
    world_file: worlds/sorting.yaml
    physics_rate: 240.0        # Hz
    publish_rate: 100.0        # Hz of /joint_states and odometry, as the robot's controllers
    real_time_factor: 1.0
    base_topic: /omni_base_controller/joint_trajectory
    arm_topic: /arm_trajectory_controller/joint_trajectory
    gripper_topic: /gripper_controller/joint_trajectory
    joint_states_topic: /joint_states
    wheel_odom_topic: /omni_base_controller/wheel_odom
    odom_topic: /odom          # the robot's simulators and nav2 publish this one too
    odom_frame: odom           # odometry frames, as the robot's: odom -> base_footprint
    base_frame: base_footprint
    snapshot_dir: ~/.cache/rlgp/snapshots
    # camera_eye / camera_target (m, world frame): unset, the camera overlooks the whole world
