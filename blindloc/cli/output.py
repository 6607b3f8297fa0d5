"""Where the CLI's words go: data to stdout or files, talk (progress, warnings) to stderr."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from blindloc.errors import InputError
from blindloc.world.cache import atomic_write

err = Console(stderr=True, highlight=False, soft_wrap=True, markup=False)


class PipeClosed(Exception):
    """Stdout's reader went away; not an OSError, so that no layer below reports it."""


def warn(message: str) -> None:
    """Print a warning line on stderr (plain text: no markup is interpreted)."""
    err.print(Text.assemble(("warning:", "yellow"), " ", message))


@contextmanager
def progress_bar(label: str, quiet: bool) -> Iterator[Callable[[int, int], None]]:
    """Yield a ``callback(done, total)`` that drives a rich progress bar on stderr."""
    if quiet or not err.is_terminal:
        # No bar at all, not a disabled one: rich 13.8 (our floor) ends even that with a newline.
        yield lambda done, total: None
        return
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
                  "{task.total}"), TimeElapsedColumn(), console=err, transient=True) as bar:
        task = bar.add_task(label, total=None)

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)

        yield update


@contextmanager
def status_line(label: str, quiet: bool) -> Iterator[Callable[[str], None]]:
    """Yield a ``callback(text)`` that rewrites one transient status line on stderr."""
    if quiet or not err.is_terminal:
        yield lambda text: None
        return
    with Progress(TextColumn("{task.description}"), TimeElapsedColumn(), console=err,
                  transient=True) as bar:
        task = bar.add_task(label)

        def update(text: str) -> None:
            bar.update(task, description=text)

        yield update


def emit(data: str | Table) -> None:
    """Write a line (or a rich table) of data to stdout."""
    try:
        if isinstance(data, str):
            sys.stdout.write(data + "\n")
        else:
            Console(highlight=False).print(data)
        sys.stdout.flush()
    except BrokenPipeError:
        raise PipeClosed() from None


def check_output(path: Path) -> None:
    """Refuse an output path that names a directory."""
    if path.name in ("", ".", "..") or path.is_dir():
        raise InputError(f"{path}: is a directory, not a file to write to")


def write_output(path: Path, write: Callable[[], None]) -> None:
    """Run ``write``; a file system error becomes a one-line InputError naming ``path``."""
    try:
        write()
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename and str(exc.filename) != str(path) else ""
        raise InputError(f"{path}: cannot write: {exc.strerror or exc}{where}") from None


def write_bytes(output: str, data: bytes) -> None:
    """Write binary output to a file (atomically) or, for ``-``, to stdout."""
    if output == "-":
        try:
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        except BrokenPipeError:
            raise PipeClosed() from None
        return
    target = Path(output)
    check_output(target)
    write_output(target, lambda: atomic_write(target, data))


def put_text(output: str, text: str) -> None:
    """Write text output: to stdout for ``-``, else atomically to the file."""
    if output == "-":
        emit(text.rstrip("\n"))
    else:
        write_bytes(output, text.encode())


def rounded(a: Any) -> Any:
    """Return an array as nested lists of floats rounded to 9 decimals (for JSON)."""
    import numpy as np

    return np.round(np.asarray(a, dtype=np.float64), 9).tolist()
