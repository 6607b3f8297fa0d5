"""BLAS on one thread: what the command line, the tests and the benchmarks run with."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from blindloc.cli.threads import THREAD_VARIABLES

PROBE = """
import json, os
import numpy  # BLAS loaded before it is limited, as the command line finds it
from threadpoolctl import threadpool_info
from blindloc.cli.threads import THREAD_VARIABLES, one_blas_thread
one_blas_thread()
print(json.dumps({"blas": [i["num_threads"] for i in threadpool_info()
                           if i["user_api"] == "blas"],
                  "env": {k: os.environ.get(k) for k in THREAD_VARIABLES}}))
"""


def probe(**env: str) -> dict[str, object]:
    clean = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    done = subprocess.run([sys.executable, "-c", PROBE], env={**clean, **env},
                          capture_output=True, text=True, timeout=120, check=True)
    return dict(json.loads(done.stdout))


def test_blas_runs_on_one_thread_here_and_in_the_processes_started_later() -> None:
    got = probe()
    assert got["blas"] and set(got["blas"]) == {1}          # type: ignore[arg-type]
    assert got["env"] == dict.fromkeys(THREAD_VARIABLES, "1")


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2,
                    reason="OpenBLAS starts no more threads than the cores it may use")
def test_a_thread_count_the_user_set_is_left_as_it_is() -> None:
    got = probe(OPENBLAS_NUM_THREADS="2")
    assert set(got["blas"]) == {2}                          # type: ignore[arg-type]
    assert got["env"]["OMP_NUM_THREADS"] is None            # type: ignore[index]
