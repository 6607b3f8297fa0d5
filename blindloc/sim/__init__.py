"""Simulation: robots of the real physics driving a plan, and how robust a plan is.

:mod:`~blindloc.sim.simulate` runs Monte Carlo robots through a plan's headings;
:mod:`~blindloc.sim.robustness` repeats that under more heading noise and spin-rate biases.
It knows the geometry, not the belief models: a simulation checks them from outside.
"""
