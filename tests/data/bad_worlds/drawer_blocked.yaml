# malformed on purpose: the opened drawer hits a wall
name: fixture
workspace:
  min: [-2.0, -2.0, 0.0]
  max: [3.0, 3.0, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_table1
  min: [0.8, -0.5, 0.62]
  max: [1.4, 0.5, 0.95]
bodies:
- name: table1
  kind: table
  pose:
    xyz: [1.1, 0.0, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [0.6, 1.2, 0.6]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: box1
  kind: object
  shape: box
  pose:
    xyz: [1.0, 0.0, 0.65]
    rpy: [0.0, 0.0, 0.0]
  size: [0.05, 0.05, 0.1]
  colour: red
- name: can1
  kind: object
  shape: cylinder
  pose:
    xyz: [1.0, 0.3, 0.66]
    rpy: [0.0, 0.0, 0.0]
  radius: 0.03
  height: 0.12
  colour: blue
- name: cabinet
  kind: cabinet
  pose:
    xyz: [0.0, 1.6, 0.0]
    rpy: [0.0, 0.0, -1.5707963267948966]
  steps:
  - size: [0.365, 0.38, 0.25]
    offset: [-0.1825, 0.0, 0.0]
  - size: [0.45, 0.35, 0.5]
    offset: [-0.225, 0.365, 0.0]
  colour: brown
  drawer:
    name: drawer
    size: [0.35, 0.35, 0.15]
    offset: [-0.175, 0.0, 0.265]
    axis: [1.0, 0.0, 0.0]
    max_opening: 0.28
    opening: 0.0
    wall_thickness: 0.01
    colour: white
    knob: {name: knob, radius: 0.015, length: 0.04}
- name: wall1
  kind: wall
  pose:
    xyz: [0.0, 1.35, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [1.0, 0.1, 1.0]
  colour: white
goal:
- ['on', box1, table1]
- [in, can1, drawer]
- [closed, drawer]
