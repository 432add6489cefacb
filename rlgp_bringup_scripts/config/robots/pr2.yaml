# PR2 from example-robot-data 6.0.0 with its right arm and an added planar base: shows that a second robot loads
# through the same code path. {example_robot_data} is that wheel's share folder.
name: pr2
urdf: "{example_robot_data}/example-robot-data/robots/pr2_description/urdf/pr2.urdf"
package_dirs: ["{example_robot_data}"]
planar_base:
  joints: [base_x, base_y, base_theta]
  base_link: base_footprint
  add_to_urdf: true
  xy_limits: [-10.0, 10.0]
arm_joints: [torso_lift_joint, r_shoulder_pan_joint, r_shoulder_lift_joint, r_upper_arm_roll_joint, r_elbow_flex_joint,
             r_forearm_roll_joint, r_wrist_flex_joint, r_wrist_roll_joint]
end_effector_frame: r_gripper_palm_link
gripper: {joint: r_gripper_l_finger_joint, open: 0.548, closed: 0.0}   # r_gripper_joint is a fixed joint in this URDF
home: {torso_lift_joint: 0.1, r_shoulder_lift_joint: 0.3, r_elbow_flex_joint: -1.5, r_wrist_flex_joint: -0.5}
# the pairs MoveIt's PR2 setup never checks (adjacent, always or never in contact); ignore_collision_pairs adds to them
srdf: "{example_robot_data}/example-robot-data/robots/pr2_description/srdf/pr2.srdf"
ignore_collision_pairs: []
