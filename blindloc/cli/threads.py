"""How many threads the numerical libraries may start: one, unless the user said otherwise.

numpy's and scipy's BLAS (OpenBLAS in their wheels) starts a thread per core for every matrix
product above a small size. blindloc's products are small, and its parallelism is its own:
processes, one per robot or per branch of a plan. Measured on a 2-core machine (an uncalibrated
closed-loop robot on the lab, 8 stages): one process ran in 6.9 s with BLAS on both cores and in
6.5 s on one; two processes side by side took 10.1 s each with BLAS on both cores and 6.6 s on
one. The whole test suite under two pytest workers went from 5 min to 3 min 13 s.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

#: The variables that set the thread count of OpenBLAS (the first two: OpenBLAS reads
#: OpenMP's too) and of MKL.
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Run BLAS on one thread in this process and in the processes it starts.

    A thread count the user chose for OpenBLAS (a non-empty ``OPENBLAS_NUM_THREADS`` or
    ``OMP_NUM_THREADS``) is left as it is. The choice is made in this process's environment,
    which the command line owns; calling it again does nothing more.
    """
    if any(os.environ.get(name) for name in THREAD_VARIABLES[:2]):
        return
    # Libraries loaded later, here or in a process started afresh, read the environment;
    # those this process has loaded already are told at once.
    for name in THREAD_VARIABLES:
        if not os.environ.get(name):
            os.environ[name] = "1"
    threadpool_limits(1, user_api="blas")
