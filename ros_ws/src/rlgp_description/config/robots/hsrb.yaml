# Toyota HSR-B planning config (facts: ../shared/HSR_FACTS.md). Paths are relative to this file.
name: hsrb
urdf: ../../urdf/hsrb.urdf
planar_base:
  joints: [odom_x, odom_y, odom_t]     # already in the URDF as virtual joints
  base_link: base_footprint
  add_to_urdf: false
  xy_limits: [-10.0, 10.0]
arm_joints: [arm_lift_joint, arm_flex_joint, arm_roll_joint, wrist_flex_joint, wrist_roll_joint]
end_effector_frame: hand_palm_link
gripper: {joint: hand_motor_joint, open: 1.2, closed: -0.05}
fixed_joint_values: {head_pan_joint: 0.0, head_tilt_joint: 0.0, hand_motor_joint: 1.2}
# "neutral"-like carrying posture: arm folded, wrist pointing down
home: {arm_lift_joint: 0.0, arm_flex_joint: 0.0, arm_roll_joint: -1.57, wrist_flex_joint: -1.57, wrist_roll_joint: 0.0}
# Toyota's planners' limits (HSR_FACTS.md); the URDF keeps the hardware maxima
velocity_limits: {odom_x: 0.2, odom_y: 0.2, odom_t: 1.0, arm_lift_joint: 0.15, arm_flex_joint: 1.0, arm_roll_joint: 1.0,
                  wrist_flex_joint: 1.0, wrist_roll_joint: 1.0}
acceleration_limits: {odom_x: 0.05, odom_y: 0.05, odom_t: 1.0, arm_lift_joint: 0.15, arm_flex_joint: 1.0, arm_roll_joint: 1.0,
                      wrist_flex_joint: 1.0, wrist_roll_joint: 1.0}
# Toyota ignores these pairs; adjacent links are ignored automatically. arm_roll/wrist_roll meet only through the
# 4 cm wrist_flex link, which Toyota's model also treats as adjacent.
ignore_collision_pairs:
  - [base_link, torso_lift_link]
  - [base_link, arm_lift_link]
  - [torso_lift_link, arm_lift_link]
  - [torso_lift_link, head_tilt_link]
  - [arm_roll_link, wrist_roll_link]
  - [hand_l_finger_link, hand_r_finger_link]
# IK restarts alternate between these reaching postures (palm down; palm forward), the base placed around the target
ik_seed_postures:
  - {arm_lift_joint: 0.3, arm_flex_joint: -1.4, arm_roll_joint: 0.0, wrist_flex_joint: -1.57, wrist_roll_joint: 0.0}
  - {arm_lift_joint: 0.3, arm_flex_joint: -1.57, arm_roll_joint: 0.0, wrist_flex_joint: 0.0, wrist_roll_joint: 0.0}
