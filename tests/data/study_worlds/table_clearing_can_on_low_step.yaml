# R-LGP world 'table_clearing' (schema: rlgp_core/world.py)
name: table_clearing
workspace:
  min: [-1.3, -1.6, 0.0]
  max: [2.6, 1.6, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_step1
  min: [1.091, -0.155, 0.33]
  max: [1.541, 0.155, 0.66]
- name: above_step2
  min: [1.091, -0.525, 0.51]
  max: [1.541, -0.155, 0.84]
- name: drawer_interior
  min: [0.821, 0.18, 0.38]
  max: [1.091, 0.5, 0.71]
- name: knob_path
  min: [0.741, 0.29, 0.375]
  max: [1.121, 0.39, 0.475]
- name: transit
  min: [-1.0, -1.225, 0.9]
  max: [2.241, 1.225, 0.95]
bodies:
- name: cabinet
  kind: cabinet
  pose:
    xyz: [1.091, 0.0, 0.0]
    rpy: [0.0, 0.0, 3.141593]
  steps:
  - size: [0.365, 0.37, 0.335]
    offset: [-0.1825, -0.34, 0.0]
  - size: [0.45, 0.31, 0.31]
    offset: [-0.225, 0.0, 0.0]
  - size: [0.45, 0.37, 0.49]
    offset: [-0.225, 0.34, 0.0]
  colour: brown
  drawer:
    name: drawer
    size: [0.34, 0.35, 0.15]
    offset: [-0.175, -0.34, 0.35]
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
    xyz: [1.236961, -0.090428, 0.36]
    rpy: [0.0, 0.0, 0.0]
  radius: 0.03
  height: 0.1
  colour: red
goal:
- [in, can1, drawer]
- [closed, drawer]
