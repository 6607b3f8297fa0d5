# The paper's Fig. 3: a 4 x 4 m empty square room with a point robot (robot_radius 0).
# Simplest sanity case: configuration space = the room itself; a bump-only plan
# should localize it in ~5 stages.
# Tests: parsing, discretization of a convex room, trivially-connected C-space.
format: blindloc.map/1
name: square
units: m
robot_radius: 0.0
outer:
  - [0.0, 0.0]
  - [4.0, 0.0]
  - [4.0, 4.0]
  - [0.0, 4.0]
