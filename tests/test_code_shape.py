"""Code shape: no function in algorithms/, bench/ or tasks/ is longer than MAX_LINES unless it is in
ALLOWLIST with the reason it stays long (issue 24: short, named steps a newcomer can change).

A function's length is ``end_lineno - lineno + 1`` of its ``def`` (decorators excluded, nested
functions counted in their parent and on their own).
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("algorithms", "bench", "tasks")
MAX_LINES = 60

#: ``path::qualified name`` -> why the function stays longer than MAX_LINES.
ALLOWLIST: dict[str, str] = {}


def function_lengths(root: Path = REPO) -> dict[str, int]:
    """``path::qualified name`` -> lines of every function and method under :data:`ROOTS`."""
    out: dict[str, int] = {}

    def walk(node: ast.AST, rel: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + child.name
                out[f"{rel}::{name}"] = child.end_lineno - child.lineno + 1
                walk(child, rel, name + ".")
            elif isinstance(child, ast.ClassDef):
                walk(child, rel, prefix + child.name + ".")
            else:
                walk(child, rel, prefix)

    for top in ROOTS:
        for path in sorted((root / top).rglob("*.py")):
            rel = path.relative_to(root).as_posix()
            walk(ast.parse(path.read_text(), filename=rel), rel, "")
    return out


def test_no_function_longer_than_max_lines_outside_the_allowlist():
    long = {k: n for k, n in function_lengths().items() if n > MAX_LINES and k not in ALLOWLIST}
    assert not long, (f"functions over {MAX_LINES} lines (split them into named steps, or add them to "
                      f"ALLOWLIST with the reason they stay long): {long}")


def test_every_allowlist_entry_names_a_function_with_a_reason():
    """An entry whose function no longer exists (renamed, or split) is stale: remove it. An entry for a
    function that is now short may stay until the branches are merged."""
    lengths = function_lengths()
    assert not [k for k in ALLOWLIST if k not in lengths], "stale ALLOWLIST entries"
    assert all(why.strip() for why in ALLOWLIST.values())


def test_the_walk_finds_a_long_function(tmp_path):
    """The measure itself: a 61-line function is found, under its class's qualified name."""
    (tmp_path / "algorithms").mkdir()
    body = "\n".join(f"        x{i} = {i}" for i in range(60))
    (tmp_path / "algorithms" / "m.py").write_text(f"class C:\n    def f(self):\n{body}\n")
    assert function_lengths(tmp_path) == {"algorithms/m.py::C.f": 61}
