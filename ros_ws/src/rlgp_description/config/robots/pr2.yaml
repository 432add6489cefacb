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
# the palm's x axis points along the fingers: the planner's hand frame (z along the approach, y across the fingers)
# is it turned a quarter about y; the object centre between the fingertip pads 0.18 m out (r_gripper_tool_frame)
grasp: {hand_rpy: [0.0, 1.5707963267948966, 0.0], depth: 0.18, fingertip_length: 0.2}
gripper: {joint: r_gripper_l_finger_joint, open: 0.548, closed: 0.0}   # r_gripper_joint is a fixed joint in this URDF
home: {torso_lift_joint: 0.1, r_shoulder_lift_joint: 0.3, r_elbow_flex_joint: -1.5, r_wrist_flex_joint: -0.5}
# the left arm, not planned, in pr2_tuck_arms' tucked pose (at zero it sticks forward at shoulder height)
fixed_joint_values: {l_shoulder_pan_joint: 0.06, l_shoulder_lift_joint: 1.25, l_upper_arm_roll_joint: 1.79,
                     l_elbow_flex_joint: -1.68, l_forearm_roll_joint: -1.73, l_wrist_flex_joint: -0.1,
                     l_wrist_roll_joint: -0.09}
# IK restarts alternate between these reaching postures, the base placed around the target: over a table with the
# elbow up (upper arm rolled half a turn, so the elbow bends down; the forearm rolled back, so the wrist flex points
# the gripper forward, level), the wrist at 0.92 m and 0.82 m, 0.58-0.62 m ahead; and forward at shoulder height
# (1.26 m). From the home posture alone, IK reaching grasp height drooped the arm into the table top: 18 of 30 grasp
# points on a table were reached, with these 30 of 30.
ik_seed_postures:
  - {torso_lift_joint: 0.3, r_shoulder_lift_joint: -0.3, r_upper_arm_roll_joint: -3.14, r_elbow_flex_joint: -1.4,
     r_forearm_roll_joint: 3.14, r_wrist_flex_joint: -1.0}
  - {torso_lift_joint: 0.3, r_shoulder_lift_joint: 0.0, r_upper_arm_roll_joint: -3.14, r_elbow_flex_joint: -1.0,
     r_forearm_roll_joint: 3.14, r_wrist_flex_joint: -1.0}
  - {torso_lift_joint: 0.2, r_shoulder_lift_joint: 0.0, r_elbow_flex_joint: -1.0, r_wrist_flex_joint: -0.6}
# the pairs MoveIt's PR2 setup never checks (adjacent, always or never in contact); ignore_collision_pairs adds to them
# the PR2's meshes at the HSR's overshoots (2 cm hand, 5 cm arm, 3 cm discs) take 185 spheres and 90 discs (the
# HSR: 22 and 21) and 3-object pick-and-place spent minutes in level 2; with these, 75 and 26, and about half the
# planning time (docs/BENCHMARKS.md). The fingertips keep 3 cm: a top grasp puts them 3-4 cm above the table
collision_spheres: {hand_overshoot: 0.03, arm_overshoot: 0.10, planar_overshoot: 0.08}
srdf: "{example_robot_data}/example-robot-data/robots/pr2_description/srdf/pr2.srdf"
ignore_collision_pairs: []
