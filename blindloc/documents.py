"""Documents handed to us (plans, profiles, logs, map metadata): text to values, checked.

Every reader parses through :func:`load_json` or :func:`load_yaml` and checks the fields its
commands read with :func:`check`, so that whatever a file holds, a bad one is one
:class:`~blindloc.errors.InputError` line naming the file, the field's path
(``steps[3].turn``) and what is wrong, never a traceback from deeper down. Fields not listed
are left alone: the formats grow.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import yaml

from blindloc.errors import InputError

#: Brackets opened in a row beyond which a text is refused unparsed: PyYAML's scanner takes
#: time quadratic in the depth of a flow collection (1.5 s at 2,000 deep), and no file of
#: ours nests more than a few levels.
MAX_DEPTH = 100
_DEEP = re.compile(r"(?:[\[{]\s*){" + str(MAX_DEPTH) + "}")

#: The largest magnitude a number with no range of its own may have: far beyond any metre,
#: radian or second, and still a float after any arithmetic of ours.
HUGE = 1e12


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a JSON number")


def too_deep(text: str) -> bool:
    """Whether ``text`` opens more than :data:`MAX_DEPTH` brackets in a row."""
    return _DEEP.search(text) is not None


def load_json(text: str, source: str) -> Any:
    """Parse JSON text; NaN, infinities and nesting too deep to walk are refused.

    Raises
    ------
    InputError
        ``source:line:column: not JSON: ...`` (or why the value cannot be read).
    """
    try:
        return json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as e:
        raise InputError(f"{source}:{e.lineno}:{e.colno}: not JSON: {e.msg}") from None
    except ValueError as e:  # a NaN or an infinity, from parse_constant
        raise InputError(f"{source}: not JSON: {e}") from None
    except RecursionError:
        raise InputError(f"{source}: not JSON that blindloc reads: nested too deeply") from None


def load_yaml(text: str, source: str) -> Any:
    """Parse YAML (JSON is YAML too); nesting too deep to walk is refused.

    Raises
    ------
    InputError
        ``source:line: not valid YAML: ...``, on one line.
    """
    if too_deep(text):
        raise InputError(f"{source}: not YAML that blindloc reads: nested too deeply")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(yaml_problem(exc, source)) from None
    except RecursionError:
        raise InputError(f"{source}: not YAML that blindloc reads: nested too deeply") from None


def compose_yaml(text: str, source: str) -> yaml.Node | None:
    """Compose YAML into its node tree (for line numbers), as :func:`load_yaml` refuses."""
    if too_deep(text):
        raise InputError(f"{source}: not YAML that blindloc reads: nested too deeply")
    try:
        return yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise InputError(yaml_problem(exc, source)) from None
    except RecursionError:
        raise InputError(f"{source}: not YAML that blindloc reads: nested too deeply") from None


def yaml_problem(exc: yaml.YAMLError, source: str) -> str:
    """Return one line for a YAML error: the file, its line, the problem."""
    mark = getattr(exc, "problem_mark", None)
    where = f"{source}:{mark.line + 1}" if mark is not None else source
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    return f"{where}: not valid YAML: {problem}"


def number(value: Any, where: str, source: str, lo: float = -HUGE, hi: float = HUGE,
           open_lo: bool = False) -> float:
    """Return the finite number ``value`` (at ``where`` in ``source``), checked in range.

    Booleans are not numbers here, and an integer too large for a float is out of range.
    """
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    x = math.nan
    if ok:
        try:
            x = float(value)
        except OverflowError:
            ok = False
    if not ok or not math.isfinite(x) or x < lo or x > hi or (open_lo and x == lo):
        bounds = "" if (lo, hi) == (-HUGE, HUGE) else \
            f" in {'(' if open_lo else '['}{lo:g}, {hi:g}]"
        raise InputError(f"{source}: {where} must be a finite number{bounds}, got "
                         f"{_shown(value)}")
    return x


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


Kind = Literal["number", "integer", "string", "bool", "object", "list", "point"]


@dataclass(frozen=True)
class Field:
    """One field a command reads: its path, what it must hold, whether it may be absent.

    ``path`` is dotted; ``[]`` stands for every item of a list (``steps[].turn``). A number
    lies in ``lo .. hi`` (open at ``lo`` with ``open_lo``); a string is one of ``choices``
    when they are given; a point is ``[x, y]`` of numbers in ``lo .. hi``. Null stands for
    absent only where ``nullable`` says so (where its readers take it so).
    """

    path: str
    kind: Kind
    lo: float = -HUGE
    hi: float = HUGE
    open_lo: bool = False
    optional: bool = False
    choices: tuple[str, ...] = ()
    nullable: bool = False


def _at(doc: Any, parts: list[str], where: str) -> Iterator[tuple[str, Any, bool]]:
    """Every (path, value, present) the remaining ``parts`` reach from ``doc``."""
    if not parts:
        yield where, doc, True
        return
    head, rest = parts[0], parts[1:]
    every = head.endswith("[]")
    key = head[:-2] if every else head
    name = f"{where}.{key}" if where else key
    if not isinstance(doc, dict) or key not in doc:
        # A parent absent or not an object is its own field's to report.
        if isinstance(doc, dict) and not rest and not every:
            yield name, None, False
        return
    if not every:
        yield from _at(doc[key], rest, name)
        return
    items = doc[key]
    if not isinstance(items, list):
        return  # the list's own field says what it must be
    for i, item in enumerate(items):
        yield from _at(item, rest, f"{name}[{i}]")


def check(doc: Any, fields: list[Field], source: str) -> None:
    """Check every field of ``fields`` in ``doc``; raise one InputError line for the first bad.

    A field under a parent that is absent or not an object is left to the parent's own
    field (list parents before their children).
    """
    if not isinstance(doc, dict):
        raise InputError(f"{source}: the top level must be an object, got {_shown(doc)}")
    for f in fields:
        for where, value, present in _at(doc, f.path.split("."), ""):
            if not present:
                if not f.optional:
                    raise InputError(f"{source}: {where} is missing")
                continue
            if value is None and f.nullable:
                continue
            _check_value(f, value, where, source)


def _check_value(f: Field, value: Any, where: str, source: str) -> None:
    if f.kind == "number":
        number(value, where, source, f.lo, f.hi, f.open_lo)
        return
    if f.kind == "point":
        if not (isinstance(value, list) and len(value) == 2):
            raise InputError(f"{source}: {where} must be [x, y] in metres, got "
                             f"{_shown(value)}")
        for i, v in enumerate(value):
            number(v, f"{where}[{i}]", source, f.lo, f.hi)
        return
    kinds: dict[str, tuple[type, ...]] = {"integer": (int,), "string": (str,), "bool": (bool,),
                                          "object": (dict,), "list": (list,)}
    ok = isinstance(value, kinds[f.kind])
    if ok and f.kind == "integer":
        ok = not isinstance(value, bool) and f.lo <= int(value) <= f.hi
    if not ok:
        what = {"integer": f"an integer in {f.lo:g}..{f.hi:g}", "string": "a string",
                "bool": "true or false", "object": "an object", "list": "a list"}[f.kind]
        raise InputError(f"{source}: {where} must be {what}, got {_shown(value)}")
    if f.choices and value not in f.choices:
        raise InputError(f"{source}: {where} must be one of "
                         f"{', '.join(repr(c) for c in f.choices)}, got {_shown(value)}")
