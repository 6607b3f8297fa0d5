"""The ``blindloc`` command line: each command parses, calls one core function, presents.

Data goes to stdout, talk (summaries, progress, warnings, errors) to stderr. Every error on
bad input is one red line naming the file and what is wrong, with exit code 1. The commands
are grouped by what they do: :mod:`~blindloc.cli.maps` (maps and geometry),
:mod:`~blindloc.cli.localize` (track, plan), :mod:`~blindloc.cli.check` (simulate),
:mod:`~blindloc.cli.draw` (render), :mod:`~blindloc.cli.robot` (execute),
:mod:`~blindloc.cli.emulate`, :mod:`~blindloc.cli.calibrate`, :mod:`~blindloc.cli.closed`
(localize) and
:mod:`~blindloc.cli.examples` (maps, demo); importing them registers
them on the one Typer app of :mod:`~blindloc.cli.app`.
"""

# isort: off
# The order of registration is the order in which --help lists the commands.
from blindloc.cli import maps, localize, check, draw, robot, emulate, calibrate, closed
from blindloc.cli import examples
# isort: on
from blindloc.cli.app import ExitCode, app, main

__all__ = ["ExitCode", "app", "calibrate", "check", "closed", "draw", "emulate", "examples",
           "localize", "main", "maps", "robot"]
