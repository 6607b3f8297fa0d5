# The paper's Fig. 10 (right), a problematic environment: a star-shaped room with
# five long narrow arms (0.6-0.8 m wide, 2.0-3.0 m long measured from the hub, at
# irregular angles 0/75/160/235/300 deg), robot_radius 0.17 m. Arm lengths, widths and
# angles all differ, so there is no symmetry. Hub centre is at (2.674, 2.340).
# Tests: C-space of narrow arms (0.26-0.46 m wide strips), long free paths with few
# distinguishing bumps; localization is hard/slow here.
format: blindloc.map/1
name: arms
units: m
robot_radius: 0.17
outer:
  - [4.227, 0.35]
  - [3.28, 1.99]
  - [5.674, 1.99]
  - [5.674, 2.69]
  - [3.078, 2.69]
  - [3.533, 4.387]
  - [2.954, 4.543]
  - [2.495, 2.831]
  - [0.274, 3.639]
  - [0.0, 2.888]
  - [2.12, 2.116]
  - [1.261, 0.888]
  - [1.793, 0.515]
  - [2.632, 1.713]
  - [3.621, 0.0]
