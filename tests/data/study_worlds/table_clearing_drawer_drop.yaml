# R-LGP world 'table_clearing' (schema: rlgp_core/world.py)
name: table_clearing
workspace:
  min: [-1.3, -1.6, 0.0]
  max: [2.6, 1.6, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_step1
  min: [1.111, -0.175, 0.43]
  max: [1.561, 0.175, 0.76]
- name: above_step2
  min: [1.111, -0.535, 0.63]
  max: [1.561, -0.175, 0.96]
- name: drawer_interior
  min: [0.841, 0.2, 0.31]
  max: [1.111, 0.51, 0.64]
- name: knob_path
  min: [0.761, 0.305, 0.305]
  max: [1.141, 0.405, 0.405]
- name: transit
  min: [-1.0, -1.235, 0.9]
  max: [2.261, 1.235, 0.95]
bodies:
- name: cabinet
  kind: cabinet
  pose:
    xyz: [1.111, 0.0, 0.0]
    rpy: [0.0, 0.0, 3.141593]
  steps:
  - size: [0.365, 0.36, 0.265]
    offset: [-0.1825, -0.355, 0.0]
  - size: [0.45, 0.35, 0.41]
    offset: [-0.225, 0.0, 0.0]
  - size: [0.45, 0.36, 0.61]
    offset: [-0.225, 0.355, 0.0]
  colour: brown
  drawer:
    name: drawer
    size: [0.33, 0.35, 0.15]
    offset: [-0.175, -0.355, 0.28]
    axis: [1.0, 0.0, 0.0]
    max_opening: 0.28
    opening: 0.0
    wall_thickness: 0.01
    colour: white
    knob: {name: knob, radius: 0.015, length: 0.04}
- name: can1
  kind: object
  shape: cylinder
  pose:
    xyz: [1.221985, -0.001511, 0.46]
    rpy: [0.0, 0.0, 0.0]
  radius: 0.03
  height: 0.1
  colour: orange
goal:
- [in, can1, drawer]
- [closed, drawer]
