"""The package's shape: small modules, each saying in one line what it is (issue 13)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "blindloc"
MODULES = sorted(PACKAGE.rglob("*.py"))

#: Most lines in one module (the guide: none over ~450).
MOST_LINES = 450


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_is_small_and_says_what_it_is(path: Path) -> None:
    text = path.read_text()
    assert len(text.splitlines()) <= MOST_LINES, f"{path.name}: split it"
    doc = ast.get_docstring(ast.parse(text))
    assert doc, f"{path.name} has no docstring"
    first = doc.splitlines()[0]
    # One line that is a whole sentence or phrase (ends in a full stop), not a wrapped one.
    assert first.endswith((".", ":")) and len(first) <= 100, first


def test_only_the_cli_imports_the_cli() -> None:
    for path in MODULES:
        if path.parent.name == "cli" or path.name == "__main__.py":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("blindloc.cli"), path
            elif isinstance(node, ast.Import):
                assert all(not a.name.startswith("blindloc.cli") for a in node.names), path


def test_help_lists_the_commands_in_the_order_of_the_pipeline(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    from blindloc.cli import main

    monkeypatch.setenv("COLUMNS", "200")
    assert main(["--help"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.split("Commands:")[1]
              .splitlines() if line.startswith("  ") and line.split()]
    assert listed[:11] == ["discretize", "visibility", "convert", "track", "plan", "simulate",
                           "render", "execute", "emulate", "calibrate", "localize"]
