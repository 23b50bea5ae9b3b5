"""The shape of the code a newcomer reads: no function longer than a screen and a half,
a README that fits on two screens (CONTRIBUTING.md says why)."""

from __future__ import annotations

import ast

from conftest import PROJECT_ROOT

MAX_FUNCTION_LINES = 100
MAX_README_LINES = 80


def _functions(folder: str) -> list[tuple[int, str]]:
    found = []
    for path in sorted((PROJECT_ROOT / folder).rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno is not None
                lines = node.end_lineno - node.lineno + 1
                where = f"{path.relative_to(PROJECT_ROOT)}:{node.lineno} {node.name}"
                found.append((lines, where))
    return found


def test_no_function_is_longer_than_a_hundred_lines() -> None:
    found = _functions("maniwav_data") + _functions("cli")
    assert len(found) > 500  # the scan reads the real tree
    long = sorted((f for f in found if f[0] > MAX_FUNCTION_LINES), reverse=True)
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines (decorators aside):\n" + "\n".join(
        f"  {lines:4d}  {where}" for lines, where in long
    )


def test_the_readme_fits_on_two_screens() -> None:
    lines = (PROJECT_ROOT / "README.md").read_text().splitlines()
    assert 10 < len(lines) < MAX_README_LINES, f"README.md has {len(lines)} lines"
