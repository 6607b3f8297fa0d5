"""Independent simulations over worker processes, their results in a fixed order.

The work is a function of one item (a block of robots, a grid point), and its result must
not depend on which process computes it: every item draws from random streams of its own.
The workers are forked, so the function, a closure over the world, is inherited rather than
pickled; only the items and the results cross between processes.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

from blindloc.errors import InputError

T = TypeVar("T")
R = TypeVar("R")

_work: Callable[[Any], Any] | None = None


def processes(jobs: int) -> int:
    """Return the worker processes ``jobs`` asks for: itself, or the machine's cores for 0."""
    if jobs < 0:
        raise InputError(f"--jobs must be >= 0 (0: the machine's cores), got {jobs}")
    return jobs or max(os.cpu_count() or 1, 1)


def ordered(work: Callable[[T], R], items: Sequence[T], jobs: int,
            done: Callable[[int], None] | None = None) -> list[R]:
    """Return ``[work(x) for x in items]``, computed over ``jobs`` processes (0: every core).

    ``done(i)`` is called as each result is in, in the items' order. One process (or one
    item) runs here, with no pool.
    """
    n = min(processes(jobs), len(items))
    if n <= 1:
        out = []
        for i, item in enumerate(items):
            out.append(work(item))
            if done is not None:
                done(i)
        return out
    context = multiprocessing.get_context("fork")
    with ProcessPoolExecutor(n, mp_context=context, initializer=_install,
                             initargs=(work,)) as pool:
        results = []
        for i, result in enumerate(pool.map(_call, items)):
            results.append(result)
            if done is not None:
                done(i)
        return results


def _install(work: Callable[[Any], Any]) -> None:
    global _work
    _work = work


def _call(item: Any) -> Any:
    assert _work is not None
    return _work(item)
