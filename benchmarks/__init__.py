"""Benchmarks and the results tables: ``python -m benchmarks.NAME``.

Every table runs with BLAS on one thread per process, as the command line does
(:mod:`blindloc.cli.threads`): their process pools would otherwise share the cores with
BLAS's own threads.
"""

from blindloc.cli.threads import one_blas_thread

one_blas_thread()
