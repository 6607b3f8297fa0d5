"""Belief models: where the robot may be, and how a stage moves that mass.

:mod:`~blindloc.belief.cell` is the paper's belief over cells (Algorithm 1),
:mod:`~blindloc.belief.joint` the belief over (cell, accumulated heading error) that the
physics follows, :mod:`~blindloc.belief.clock` the drive's measured duration as evidence,
:mod:`~blindloc.belief.interior` the first drive of a robot put down anywhere, and
:mod:`~blindloc.belief.track` passive localization: a belief through commanded headings.
Nothing here plans or simulates.
"""
