# R-LGP world 'table_clearing' (schema: rlgp_core/world.py)
name: table_clearing
workspace:
  min: [-1.3, -1.6, 0.0]
  max: [2.6, 1.6, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_step1
  min: [1.109, -0.19, 0.32]
  max: [1.559, 0.2, 0.65]
- name: above_step2
  min: [1.109, 0.2, 0.52]
  max: [1.559, 0.56, 0.85]
- name: drawer_interior
  min: [0.839, -0.535, 0.31]
  max: [1.109, -0.215, 0.64]
- name: knob_path
  min: [0.759, -0.425, 0.305]
  max: [1.139, -0.325, 0.405]
- name: transit
  min: [-1.0, -1.26, 0.9]
  max: [2.259, 1.26, 0.95]
bodies:
- name: cabinet
  kind: cabinet
  pose:
    xyz: [1.109, 0.0, 0.0]
    rpy: [0.0, 0.0, 3.141593]
  steps:
  - size: [0.365, 0.37, 0.265]
    offset: [-0.1825, 0.375, 0.0]
  - size: [0.45, 0.39, 0.3]
    offset: [-0.225, -0.005, 0.0]
  - size: [0.45, 0.36, 0.5]
    offset: [-0.225, -0.38, 0.0]
  colour: brown
  drawer:
    name: drawer
    size: [0.34, 0.35, 0.15]
    offset: [-0.175, 0.375, 0.28]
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
    xyz: [1.201634, -0.11247, 0.35]
    rpy: [0.0, 0.0, 0.0]
  radius: 0.03
  height: 0.1
  colour: orange
goal:
- [in, can1, drawer]
- [closed, drawer]
