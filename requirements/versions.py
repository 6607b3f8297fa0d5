"""What `make test-oldest` and `make test-latest` need to know about versions.

``lower-bounds PYPROJECT``: print pip constraints that pin every direct dependency (the
extras' too) at exactly its lower bound; a dependency without a ``>=`` bound is an error,
since its oldest supported version would then be untested.

``drift LOCK``: print, for each locked package installed at another version, both versions
(what tomorrow's fresh install would bring that the lock does not).
"""

from __future__ import annotations

import re
import sys
import tomllib
from importlib import metadata

# A requirement as pyproject.toml spells ours: a name, optional [extras], then specifiers.
REQUIREMENT = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(\[[^\]]*\])?\s*(.*)$")
LOWER = re.compile(r">=\s*([^,;\s]+)")
PINNED = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s\\;]+)", re.MULTILINE)


def normalize(name: str) -> str:
    """Return a distribution name as PEP 503 compares them."""
    return re.sub(r"[-_.]+", "-", name).lower()


def lower_bounds(pyproject: str) -> list[str]:
    """Return ``name==version`` for every direct dependency of ``pyproject``."""
    with open(pyproject, "rb") as f:
        project = tomllib.load(f)["project"]
    wanted = list(project.get("dependencies", []))
    for extra in project.get("optional-dependencies", {}).values():
        wanted += extra
    pins = []
    for spec in wanted:
        match = REQUIREMENT.match(spec)
        bound = LOWER.search(match.group(3)) if match else None
        if match is None or bound is None:
            raise SystemExit(f"{pyproject}: {spec!r} has no lower bound (>=): give it one, "
                             "so that make test-oldest tests it")
        pins.append(f"{normalize(match.group(1))}=={bound.group(1)}")
    return pins


def drift(lock: str) -> list[str]:
    """Return one line per locked package installed here at another version."""
    with open(lock, encoding="utf-8") as f:
        locked = {normalize(n): v for n, v in PINNED.findall(f.read())}
    lines = []
    for name, version in sorted(locked.items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
        if have != version:
            lines.append(f"{name}: locked {version}, newest {have}")
    return lines


def main(argv: list[str]) -> int:
    """Run one of the two commands (see the module's docstring)."""
    if len(argv) != 2 or argv[0] not in ("lower-bounds", "drift"):
        print("usage: versions.py lower-bounds PYPROJECT | drift LOCK", file=sys.stderr)
        return 2
    if argv[0] == "lower-bounds":
        print("\n".join(lower_bounds(argv[1])))
        return 0
    lines = drift(argv[1])
    print("\n".join(lines) if lines else f"every installed package is at its {argv[1]} version")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
