# R-LGP world 'pr2_pick_and_place' (schema: rlgp_reachability_srv/world.py)
name: pr2_pick_and_place
workspace:
  min: [-1.4, -1.7, 0.0]
  max: [2.3, 3.3, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_table1
  min: [0.64, -0.692, 0.72]
  max: [1.24, 0.508, 1.05]
- name: above_tray
  min: [0.215, 1.707, 0.75]
  max: [0.485, 1.977, 1.08]
- name: transit
  min: [-1.035, -1.392, 0.9]
  max: [1.94, 2.942, 0.95]
bodies:
- name: table1
  kind: table
  pose:
    xyz: [0.94, -0.092, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [0.6, 1.2, 0.7]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: table2
  kind: table
  pose:
    xyz: [0.265, 1.942, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [1.2, 0.6, 0.72]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: tray
  kind: tray
  pose:
    xyz: [0.35, 1.842, 0.72]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: purple
- name: box1
  kind: object
  shape: box
  pose:
    xyz: [0.936598, 0.377878, 0.75]
    rpy: [0.0, 0.0, -1.562]
  size: [0.05, 0.05, 0.1]
  colour: red
- name: box2
  kind: object
  shape: box
  pose:
    xyz: [0.9116, -0.595728, 0.75]
    rpy: [0.0, 0.0, -1.019]
  size: [0.05, 0.05, 0.1]
  colour: green
- name: box3
  kind: object
  shape: box
  pose:
    xyz: [0.786916, -0.047222, 0.75]
    rpy: [0.0, 0.0, -0.243]
  size: [0.05, 0.05, 0.1]
  colour: blue
goal:
- ['on', box1, tray]
- ['on', box2, tray]
- ['on', box3, tray]
