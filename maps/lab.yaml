# A simple ~5 x 4 m lab room for a Roomba (robot_radius 0.17 m), no holes.
# Three concavities: a 0.5 x 0.4 m pillar notch in the south wall, an L-shaped
# north-east corner (0.9 x 1.0 m block cut out) and a 0.8 m wide, 0.6 m deep alcove
# in the north wall. No rotational or mirror symmetry, so full localization is possible.
# Tests: non-convex outer ring, C-space of a concave room, the default `make demo` map.
format: blindloc.map/1
name: lab
units: m
robot_radius: 0.17
outer:
  - [0.0, 0.0]
  - [1.8, 0.0]          # pillar notch in south wall
  - [1.8, 0.4]
  - [2.3, 0.4]
  - [2.3, 0.0]
  - [5.0, 0.0]
  - [5.0, 2.6]          # L-shaped NE corner
  - [4.1, 2.6]
  - [4.1, 3.6]
  - [2.9, 3.6]          # alcove in north wall
  - [2.9, 4.2]
  - [2.1, 4.2]
  - [2.1, 3.6]
  - [0.0, 3.6]
