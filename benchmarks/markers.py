"""Generated text in hand-written pages: between ``<!-- name -->`` and ``<!-- /name -->``."""

from __future__ import annotations

import re
from pathlib import Path


def fill(page: Path, marker: str, text: str) -> None:
    """Replace what lies between the page's ``marker`` comments with ``text``.

    The page is read only now (it may have been edited while the numbers were computed), and
    a page without the markers is an error rather than silently left as it was.
    """
    body = page.read_text()
    pattern = re.compile(rf"(<!-- {re.escape(marker)} -->\n).*?(<!-- /{re.escape(marker)} -->)",
                         flags=re.S)
    if pattern.search(body) is None:
        raise SystemExit(f"{page}: no <!-- {marker} --> ... <!-- /{marker} --> markers")
    page.write_text(pattern.sub(lambda m: m[1] + text + m[2], body, count=1))
    print(f"wrote {page.name} ({marker})", flush=True)


def jobs_text(jobs: int) -> str:
    """How a table says which ``--jobs`` its plans ran with."""
    if jobs == 0:
        return "the default --jobs (one process below 2,000 cells)"
    return f"--jobs {jobs}"
