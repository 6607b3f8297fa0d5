# A 6 x 4 m jagged room, robot_radius 0.17 m: irregular triangular sawtooth teeth
# (0.45-0.8 m wide, 0.2-0.5 m deep, asymmetric peaks) along the south, east and west
# walls; the north wall is straight. Irregular tooth sizes break all symmetry.
# Tests: many short edges / reflex vertices, C-space boundary arcs, many bump
# contact regions with similar local geometry (teeth stay wide enough that C is one piece).
format: blindloc.map/1
name: jagged
units: m
robot_radius: 0.17
outer:
  - [0.0, 0.0]
  - [0.42, 0.3]
  - [0.6, 0.0]
  - [0.78, 0.2]
  - [1.05, 0.0]
  - [1.65, 0.45]
  - [1.85, 0.0]
  - [2.1, 0.25]
  - [2.35, 0.0]
  - [2.56, 0.35]
  - [3.05, 0.0]
  - [3.407, 0.3]
  - [3.6, 0.0]
  - [4.2, 0.5]
  - [4.35, 0.0]
  - [6.0, 0.0]
  - [6.0, 0.6]
  - [5.6, 0.845]
  - [6.0, 1.3]
  - [5.8, 1.6]
  - [6.0, 1.8]
  - [5.55, 2.0]
  - [6.0, 2.6]
  - [5.7, 3.02]
  - [6.0, 3.2]
  - [6.0, 4.0]
  - [0.0, 4.0]
  - [0.0, 3.5]
  - [0.35, 3.305]
  - [0.0, 2.85]
  - [0.25, 2.45]
  - [0.0, 2.35]
  - [0.4, 2.013]
  - [0.0, 1.6]
  - [0.2, 1.33]
  - [0.0, 1.15]
