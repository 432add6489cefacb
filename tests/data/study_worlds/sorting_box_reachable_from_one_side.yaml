# R-LGP world 'sorting' (schema: rlgp_core/world.py)
name: sorting
workspace:
  min: [-1.3, -2.1, 0.0]
  max: [2.9, 3.6, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_table1
  min: [0.73, -1.089, 0.73]
  max: [1.85, 0.951, 1.06]
- name: above_tray_green
  min: [0.967, 1.966, 0.66]
  max: [1.237, 2.236, 0.99]
- name: above_tray_red
  min: [1.417, 1.966, 0.66]
  max: [1.687, 2.236, 0.99]
- name: transit
  min: [-1.0, -1.789, 0.9]
  max: [2.55, 3.201, 0.95]
bodies:
- name: table1
  kind: table
  pose:
    xyz: [1.29, -0.069, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [1.12, 2.04, 0.71]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: table2
  kind: table
  pose:
    xyz: [1.327, 2.201, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [0.9, 0.6, 0.63]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: tray_green
  kind: tray
  pose:
    xyz: [1.102, 2.101, 0.63]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: green
- name: tray_red
  kind: tray
  pose:
    xyz: [1.552, 2.101, 0.63]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: red
- name: box_red1
  kind: object
  shape: box
  pose:
    xyz: [1.692318, 0.752084, 0.76]
    rpy: [0.0, 0.0, 0.84]
  size: [0.05, 0.05, 0.1]
  colour: red
- name: box_green2
  kind: object
  shape: box
  pose:
    xyz: [1.046063, -0.055782, 0.76]
    rpy: [0.0, 0.0, -1.082]
  size: [0.05, 0.05, 0.1]
  colour: green
goal:
- ['on', box_red1, tray_red]
- ['on', box_green2, tray_green]
