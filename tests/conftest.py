"""What every test runs with, whatever the machine has.

Hypothesis runs the same examples on every run and machine (a test's own settings add to
this profile): a failure seen once is seen again, and no run depends on a database left by
an earlier one. matplotlib keeps its font list in a folder of the run's own, shared by the
workers and the commands the tests start: a list left by another install (one that listed
fonts of a venv since deleted, say) changes neither the figures nor what stderr says.
BLAS runs on one thread per worker, as the command line's does (:mod:`blindloc.cli.threads`):
two workers whose BLAS each used both cores ran every test half as slow again.
"""

import atexit
import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import settings

import blindloc as bl
from blindloc.cli.threads import one_blas_thread

one_blas_thread()

settings.register_profile("blindloc", derandomize=True, database=None)
settings.load_profile("blindloc")

if "MPLCONFIGDIR" not in os.environ:
    # xdist's workers inherit the controller's environment: one folder, one font list.
    os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="blindloc-mpl-")
    atexit.register(shutil.rmtree, os.environ["MPLCONFIGDIR"], True)


@pytest.fixture(scope="module")
def lab() -> bl.World:
    """The shipped lab with its visibility, no disk cache: one per test module."""
    w = bl.load(Path(__file__).resolve().parents[1] / "maps" / "lab.yaml", cache=False)
    w.visibility()
    return w
