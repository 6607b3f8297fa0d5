"""Simulated robots on a Dask cluster: ``simulate --online --scheduler ADDRESS``.

The closed loop's robots are independent given the shared run (the map's cells and
profiles, the C-space, the model, the starts: :class:`~blindloc.planning.online._Run`), and
each draws from random streams of its own. So the run is scattered once to every worker
(broadcast: one copy per worker, not one per robot), and each robot is a task that runs
against the worker's copy; the results come back in the robots' order, the same numbers as
one process gives. Dask (``distributed``, the ``cluster`` extra) is imported here only,
when a scheduler is asked for.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from blindloc.errors import InputError

#: How long a scheduler named by its address may take to answer, seconds.
CONNECT_SECONDS = 10


class Robots(Protocol):
    """What the cluster runs: robot ``r``'s simulation, from the run every robot shares."""

    def robot(self, r: int) -> Any:
        """Simulate robot ``r``."""


def on_cluster(run: Robots, trials: int, address: str | Any,
               done: Callable[[Any], None]) -> None:
    """Run robots ``0 .. trials - 1`` on the Dask cluster at ``address``.

    ``address`` is a scheduler's address (``tcp://host:8786``) or a ``distributed.Client``.
    ``done(robot)`` is called with each robot's outcome, in the robots' order.
    """
    try:
        from distributed import Client
    except ImportError as exc:
        raise InputError("--scheduler needs Dask's distributed package: pip install "
                         "'blindloc[cluster]'") from exc
    own = not isinstance(address, Client)
    client: Any = address
    if own:
        try:
            client = Client(address, timeout=f"{CONNECT_SECONDS}s")  # type: ignore[no-untyped-call]
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from exc
    try:
        shared = client.scatter(run, broadcast=True)
        futures = client.map(_robot, range(trials), run=shared, pure=False)
        # In order: a robot's result is reported once those before it are.
        for future in futures:
            done(future.result())
    finally:
        if own:
            client.close()


def _robot(r: int, run: Robots) -> Any:
    return run.robot(r)
