# A 6 x 4.5 m room with two obstacles (holes), robot_radius 0.17 m (diameter 0.34 m).
# The two holes are separated by a 0.38 m wide, 1.3 m long corridor (x 3.00..3.38),
# so the robot's configuration space there is a strip only ~0.04 m wide.
# Like the paper, the upper-left corner has a 0.40 m wide, 0.8 m deep nook
# (x 0..0.4, y 3.7..4.5) where the room is only 6 cm wider than the robot.
# Asymmetric (different hole shapes, nook on one side only).
# Tests: holes, thin C-space features, numerical robustness of buffer/discretization.
format: blindloc.map/1
name: two-holes
units: m
robot_radius: 0.17
outer:
  - [0.0, 0.0]
  - [6.0, 0.0]
  - [6.0, 4.5]
  - [1.4, 4.5]          # block beside the 0.40 m nook
  - [1.4, 3.7]
  - [0.4, 3.7]
  - [0.4, 4.5]          # nook x 0..0.4
  - [0.0, 4.5]
holes:
  - # hole A: 1.2 x 1.6 m block, west of the corridor
    - [1.8, 2.8]
    - [3.0, 2.8]
    - [3.0, 1.2]
    - [1.8, 1.2]
  - # hole B: quadrilateral, east of the corridor
    - [3.38, 2.5]
    - [4.3, 2.5]
    - [4.6, 1.3]
    - [3.38, 0.9]
