"""Geometry: from a polygon map to cells and what a straight drive from each one reaches.

:mod:`~blindloc.geometry.maps` reads and checks polygon maps, :mod:`~blindloc.geometry.rosmap`
traces ROS occupancy grids into them and :mod:`~blindloc.geometry.pieces` splits free space
into the pieces a robot can travel between. :mod:`~blindloc.geometry.cspace` builds the
configuration space of the disk robot, :mod:`~blindloc.geometry.cells` cuts its boundary into
cells, :mod:`~blindloc.geometry.visibility` (with the triangular expansion of
:mod:`~blindloc.geometry.expansion`) computes which cell each heading reaches,
:mod:`~blindloc.geometry.paths` the shortest paths between cells, and
:mod:`~blindloc.geometry.physics` the exact C-space the simulator drives in, with
:mod:`~blindloc.geometry._edgegrid` to find its walls fast. Nothing here knows a belief.
"""
