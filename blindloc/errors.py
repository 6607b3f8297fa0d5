"""The one exception root of blindloc.

Every error blindloc raises on bad input derives from :class:`BlindlocError`; the CLI turns
them into one red line on stderr and an exit code, in one place.
"""

from __future__ import annotations


class BlindlocError(Exception):
    """Base class of every error blindloc raises on purpose."""


class MapError(BlindlocError):
    """A map file is malformed, or its configuration space is unusable.

    Parameters
    ----------
    source : str
        The file the map came from (``"<stdin>"`` for standard input).
    message : str
        What is wrong, naming the ring or vertex.
    line : int or None
        1-based line in ``source`` where the offending item starts, when known.
    """

    def __init__(self, source: str, message: str, line: int | None = None) -> None:
        self.source = source
        self.line = line
        self.detail = message
        where = f"{source}:{line}" if line is not None else source
        super().__init__(f"{where}: {message}")


class CacheError(BlindlocError):
    """A cache file is corrupt, truncated or stale."""


class InputError(BlindlocError):
    """A command-line value is out of range or malformed."""


class BlindlocWarning(UserWarning):
    """Something worth knowing that did not stop the work (a stale cache entry, say)."""
