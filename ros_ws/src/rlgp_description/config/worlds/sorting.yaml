# R-LGP world 'sorting' (schema: rlgp_core/world.py)
name: sorting
workspace:
  min: [-1.3, -3.5, 0.0]
  max: [3.3, 2.0, 1.6]
robot_start: {x: 0.0, y: 0.0, yaw: 0.0}
regions:
- name: above_table1
  min: [0.737, -0.862, 0.73]
  max: [1.847, 0.948, 1.06]
- name: above_tray_green
  min: [0.7685, -2.147, 0.69]
  max: [1.0385, -1.877, 1.02]
- name: above_tray_yellow
  min: [1.1435, -2.147, 0.69]
  max: [1.4135, -1.877, 1.02]
- name: above_tray_red
  min: [1.5185, -2.147, 0.69]
  max: [1.7885, -1.877, 1.02]
- name: above_tray_blue
  min: [1.8935, -2.147, 0.69]
  max: [2.1635, -1.877, 1.02]
- name: transit
  min: [-1.0, -3.112, 0.9]
  max: [2.916, 1.648, 0.95]
bodies:
- name: table1
  kind: table
  pose:
    xyz: [1.292, 0.043, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [1.11, 1.81, 0.71]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: table2
  kind: table
  pose:
    xyz: [1.466, -2.112, 0.0]
    rpy: [0.0, 0.0, 0.0]
  size: [1.5, 0.6, 0.66]
  top_thickness: 0.05
  leg_size: 0.05
  colour: grey
- name: tray_green
  kind: tray
  pose:
    xyz: [0.9035, -2.012, 0.66]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: green
- name: tray_yellow
  kind: tray
  pose:
    xyz: [1.2785, -2.012, 0.66]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: yellow
- name: tray_red
  kind: tray
  pose:
    xyz: [1.6535, -2.012, 0.66]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: red
- name: tray_blue
  kind: tray
  pose:
    xyz: [2.0285, -2.012, 0.66]
    rpy: [0.0, 0.0, 0.0]
  size: [0.27, 0.27, 0.04]
  wall_thickness: 0.01
  colour: blue
- name: box_blue1
  kind: object
  shape: box
  pose:
    xyz: [1.333047, -0.679421, 0.76]
    rpy: [0.0, 0.0, -1.482]
  size: [0.05, 0.05, 0.1]
  colour: blue
- name: box_red2
  kind: object
  shape: box
  pose:
    xyz: [1.608538, 0.29175, 0.76]
    rpy: [0.0, 0.0, -0.365]
  size: [0.05, 0.05, 0.1]
  colour: red
- name: box_green3
  kind: object
  shape: box
  pose:
    xyz: [1.768027, -0.613367, 0.76]
    rpy: [0.0, 0.0, 0.592]
  size: [0.05, 0.05, 0.1]
  colour: green
- name: box_yellow4
  kind: object
  shape: box
  pose:
    xyz: [0.949353, 0.417315, 0.76]
    rpy: [0.0, 0.0, -0.596]
  size: [0.05, 0.05, 0.1]
  colour: yellow
goal:
- ['on', box_blue1, tray_blue]
- ['on', box_red2, tray_red]
- ['on', box_green3, tray_green]
- ['on', box_yellow4, tray_yellow]
