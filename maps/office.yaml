# A 12 x 8 m three-room office, robot_radius 0.17 m. Interior walls are 0.1 m thick:
# a N-S wall at x=5 splits off the west room (0..4.95 x 0..8); an E-W wall at y=4.5
# splits the east part into the SE room (5.05..12 x 0..4.45) and NE room (5.05..12 x 4.55..8).
# Doorways (0.85 m): door 1 west<->SE at x=5, y 2.0..2.85; door 2 SE<->NE at y=4.5,
# x 8.0..8.85; door 3 west<->NE at x=5, y 6.0..6.85. Wall pieces that touch the outer
# wall are notches of the outer ring; the T-shaped wall piece between the three doors
# is a free-standing hole. Furniture against walls (cabinets, a desk) are notches of
# the outer ring; free-standing furniture (desks, a table, pillars) are holes.
# Tests: a large multi-room map, doorways, many holes, notches; performance.
format: blindloc.map/1
name: office
units: m
robot_radius: 0.17
outer:
  - [0.0, 0.0]
  - [4.95, 0.0]         # wall stub W1a (south wall .. door 1)
  - [4.95, 2.0]
  - [5.05, 2.0]
  - [5.05, 0.0]
  - [10.2, 0.0]         # filing cabinet on south wall
  - [10.2, 0.5]
  - [11.4, 0.5]
  - [11.4, 0.0]
  - [12.0, 0.0]
  - [12.0, 4.45]        # wall stub W2b (east wall .. door 2)
  - [8.85, 4.45]
  - [8.85, 4.55]
  - [12.0, 4.55]
  - [12.0, 6.8]         # cabinet in NE corner
  - [11.4, 6.8]
  - [11.4, 8.0]
  - [5.05, 8.0]         # wall stub W1c (north wall .. door 3)
  - [5.05, 6.85]
  - [4.95, 6.85]
  - [4.95, 8.0]
  - [2.7, 8.0]          # cabinet on north wall
  - [2.7, 7.55]
  - [1.5, 7.55]
  - [1.5, 8.0]
  - [0.0, 8.0]
  - [0.0, 7.1]          # desk against west wall
  - [0.8, 7.1]
  - [0.8, 5.5]
  - [0.0, 5.5]
holes:
  - # free-standing T-shaped wall piece between doors 1, 2 and 3
    - [4.95, 6.0]
    - [5.05, 6.0]
    - [5.05, 4.55]
    - [8.0, 4.55]
    - [8.0, 4.45]
    - [5.05, 4.45]
    - [5.05, 2.85]
    - [4.95, 2.85]
  - # desk 1.6 x 0.8 m, west room
    - [1.8, 2.8]
    - [3.4, 2.8]
    - [3.4, 2.0]
    - [1.8, 2.0]
  - # square pillar 0.3 m, west room
    - [3.3, 5.5]
    - [3.6, 5.5]
    - [3.6, 5.2]
    - [3.3, 5.2]
  - # meeting table 2.6 x 1.2 m, SE room
    - [7.0, 2.7]
    - [9.6, 2.7]
    - [9.6, 1.5]
    - [7.0, 1.5]
  - # square pillar 0.3 m, SE room
    - [10.6, 3.3]
    - [10.9, 3.3]
    - [10.9, 3.0]
    - [10.6, 3.0]
  - # two desks back to back, 1.6 x 1.2 m, NE room
    - [9.0, 7.0]
    - [10.6, 7.0]
    - [10.6, 5.8]
    - [9.0, 5.8]
  - # round pillar (octagon, r 0.22 m), NE room
    - [6.803, 6.216]
    - [6.684, 6.097]
    - [6.516, 6.097]
    - [6.397, 6.216]
    - [6.397, 6.384]
    - [6.516, 6.503]
    - [6.684, 6.503]
    - [6.803, 6.384]
