<?xml version="1.0"?>
<!-- Toyota HSR-B (hsrb4s) planning model written from ../shared/HSR_FACTS.md: the kinematics of Toyota's
     description, odom_x/odom_y/odom_t as a virtual planar holonomic base, and collision primitives sized from the
     published link bounding boxes. Fingers are prismatic mimics of hand_motor_joint fitted to the derived fingertip
     separation (0.0044 m at 0, 0.135 m at 1.2 rad). -->
<robot name="hsrb">
  <material name="white"><color rgba="0.9 0.9 0.9 1"/></material>
  <material name="black"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="grey"><color rgba="0.55 0.55 0.6 1"/></material>

  <link name="odom"/>
  <link name="odom_x_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>
  <link name="odom_y_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>
  <joint name="odom_x" type="prismatic">
    <parent link="odom"/><child link="odom_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="1000" velocity="0.2"/>
  </joint>
  <joint name="odom_y" type="prismatic">
    <parent link="odom_x_link"/><child link="odom_y_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-10" upper="10" effort="1000" velocity="0.2"/>
  </joint>
  <joint name="odom_t" type="continuous">
    <parent link="odom_y_link"/><child link="base_footprint"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1000" velocity="1.0"/>
  </joint>

  <link name="base_footprint">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>
  <joint name="base_footprint_joint" type="fixed">
    <parent link="base_footprint"/><child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.2"/><mass value="30"/><inertia ixx="1.2" ixy="0" ixz="0" iyy="1.2" iyz="0" izz="0.8"/></inertial>
    <!-- wheel disc (r 0.228 with bumpers, z 0.012 .. 0.142) and the body column behind the arm (x -0.187 .. 0.038) -->
    <visual><origin xyz="0 0 0.077"/><geometry><cylinder radius="0.228" length="0.13"/></geometry><material name="white"/></visual>
    <visual><origin xyz="-0.0745 0 0.4235"/><geometry><box size="0.225 0.374 0.563"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.077"/><geometry><cylinder radius="0.228" length="0.13"/></geometry></collision>
    <collision><origin xyz="-0.0745 0 0.4235"/><geometry><box size="0.225 0.374 0.563"/></geometry></collision>
  </link>

  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/><child link="torso_lift_link"/>
    <origin xyz="0 0 0.752" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.345" effort="100" velocity="0.1"/>
    <mimic joint="arm_lift_joint" multiplier="0.5" offset="0"/>
  </joint>
  <link name="torso_lift_link">
    <inertial><origin xyz="-0.038 0 -0.3165"/><mass value="3"/><inertia ixx="0.08" ixy="0" ixz="0" iyy="0.08" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="-0.038 0 -0.3165"/><geometry><box size="0.154 0.138 0.555"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="-0.038 0 -0.3165"/><geometry><box size="0.154 0.138 0.555"/></geometry></collision>
  </link>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/><child link="head_pan_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.84" upper="1.75" effort="10" velocity="1.0"/>
  </joint>
  <link name="head_pan_link">
    <inertial><mass value="0.3"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
  </link>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/><child link="head_tilt_link"/>
    <origin xyz="0.02 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.57" upper="0.52" effort="10" velocity="1.0"/>
  </joint>
  <link name="head_tilt_link">
    <inertial><origin xyz="-0.053 0.001 0.112"/><mass value="1.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><origin xyz="-0.053 0.001 0.112"/><geometry><box size="0.194 0.218 0.276"/></geometry><material name="black"/></visual>
    <collision><origin xyz="-0.053 0.001 0.112"/><geometry><box size="0.194 0.218 0.276"/></geometry></collision>
  </link>

  <joint name="arm_lift_joint" type="prismatic">
    <parent link="base_link"/><child link="arm_lift_link"/>
    <origin xyz="0 0 0.340" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.69" effort="100" velocity="0.2"/>
  </joint>
  <link name="arm_lift_link">
    <inertial><origin xyz="0.112 0.034 -0.0515"/><mass value="1.0"/><inertia ixx="5e-3" ixy="0" ixz="0" iyy="5e-3" iyz="0" izz="5e-3"/></inertial>
    <visual><origin xyz="0.112 0.034 -0.0515"/><geometry><box size="0.13 0.218 0.177"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0.112 0.034 -0.0515"/><geometry><box size="0.13 0.218 0.177"/></geometry></collision>
  </link>
  <joint name="arm_flex_joint" type="revolute">
    <parent link="arm_lift_link"/><child link="arm_flex_link"/>
    <origin xyz="0.141 0.078 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.62" upper="0" effort="100" velocity="1.2"/>
  </joint>
  <link name="arm_flex_link">
    <inertial><origin xyz="0 0.0085 0.1"/><mass value="1.0"/><inertia ixx="5e-3" ixy="0" ixz="0" iyy="5e-3" iyz="0" izz="1e-3"/></inertial>
    <!-- capsule r 0.05 spanning z -0.037 .. 0.236: a cylinder with a sphere at each end -->
    <visual><origin xyz="0 0.0085 0.0995"/><geometry><cylinder radius="0.05" length="0.173"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0.0085 0.0995"/><geometry><cylinder radius="0.05" length="0.173"/></geometry></collision>
    <collision><origin xyz="0 0.0085 0.013"/><geometry><sphere radius="0.05"/></geometry></collision>
    <collision><origin xyz="0 0.0085 0.186"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <joint name="arm_roll_joint" type="revolute">
    <parent link="arm_flex_link"/><child link="arm_roll_link"/>
    <origin xyz="0.005 0 0.345" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="3.84" effort="100" velocity="2.0"/>
  </joint>
  <link name="arm_roll_link">
    <inertial><origin xyz="-0.006 0.0055 -0.04"/><mass value="0.5"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
    <visual><origin xyz="-0.006 0.0055 -0.04"/><geometry><box size="0.076 0.109 0.136"/></geometry><material name="white"/></visual>
    <collision><origin xyz="-0.006 0.0055 -0.04"/><geometry><box size="0.076 0.109 0.136"/></geometry></collision>
  </link>
  <joint name="wrist_flex_joint" type="revolute">
    <parent link="arm_roll_link"/><child link="wrist_flex_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.92" upper="1.22" effort="100" velocity="1.5"/>
  </joint>
  <link name="wrist_flex_link">
    <inertial><origin xyz="0 0 0.025"/><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
    <visual><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.017" length="0.04"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><cylinder radius="0.017" length="0.04"/></geometry></collision>
  </link>
  <joint name="wrist_roll_joint" type="revolute">
    <parent link="wrist_flex_link"/><child link="wrist_roll_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.92" upper="3.67" effort="100" velocity="1.5"/>
  </joint>
  <link name="wrist_roll_link">
    <inertial><origin xyz="-0.0075 0 0.094"/><mass value="0.3"/><inertia ixx="5e-4" ixy="0" ixz="0" iyy="5e-4" iyz="0" izz="5e-4"/></inertial>
    <visual><origin xyz="-0.0075 0 0.094"/><geometry><box size="0.079 0.102 0.092"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="-0.0075 0 0.094"/><geometry><box size="0.079 0.102 0.092"/></geometry></collision>
  </link>
  <joint name="hand_palm_joint" type="fixed">
    <parent link="wrist_roll_link"/><child link="hand_palm_link"/>
    <origin xyz="0.012 0 0.1405" rpy="0 0 3.14159265358979"/>
  </joint>
  <link name="hand_palm_link">
    <inertial><origin xyz="0 0 -0.024"/><mass value="0.3"/><inertia ixx="3e-4" ixy="0" ixz="0" iyy="3e-4" iyz="0" izz="3e-4"/></inertial>
    <visual><origin xyz="0 0 -0.024"/><geometry><box size="0.036 0.06 0.048"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0 -0.024"/><geometry><box size="0.036 0.06 0.048"/></geometry></collision>
  </link>
  <joint name="hand_motor_joint" type="revolute">
    <parent link="hand_palm_link"/><child link="hand_motor_dummy_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.798" upper="1.24" effort="10" velocity="1.0"/>
  </joint>
  <link name="hand_motor_dummy_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <!-- finger offset from the palm centre line: 0.0022 + 0.05435 * hand_motor (m); the finger box inner face sits on it -->
  <joint name="hand_l_finger_joint" type="prismatic">
    <parent link="hand_palm_link"/><child link="hand_l_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.041" upper="0.070" effort="10" velocity="0.06"/>
    <mimic joint="hand_motor_joint" multiplier="0.05435" offset="0.0022"/>
  </joint>
  <link name="hand_l_finger_link">
    <inertial><origin xyz="0 0.006 0.047"/><mass value="0.05"/><inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/></inertial>
    <visual><origin xyz="0 0.006 0.047"/><geometry><box size="0.03 0.012 0.094"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 0.006 0.047"/><geometry><box size="0.03 0.012 0.094"/></geometry></collision>
  </link>
  <joint name="hand_r_finger_joint" type="prismatic">
    <parent link="hand_palm_link"/><child link="hand_r_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-0.041" upper="0.070" effort="10" velocity="0.06"/>
    <mimic joint="hand_motor_joint" multiplier="0.05435" offset="0.0022"/>
  </joint>
  <link name="hand_r_finger_link">
    <inertial><origin xyz="0 -0.006 0.047"/><mass value="0.05"/><inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/></inertial>
    <visual><origin xyz="0 -0.006 0.047"/><geometry><box size="0.03 0.012 0.094"/></geometry><material name="black"/></visual>
    <collision><origin xyz="0 -0.006 0.047"/><geometry><box size="0.03 0.012 0.094"/></geometry></collision>
  </link>
</robot>
