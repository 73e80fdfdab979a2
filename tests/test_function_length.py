"""No function in flowmot/ is longer than 80 lines (``def`` to its last line, docstring
included), but the CLI's argument tables and the few listed here, each with its reason."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "flowmot"
LIMIT = 80

#: (file under flowmot/, function) -> why it may be longer.
EXCEPTIONS: dict[tuple[str, str], str] = {}


def _long_functions(package: Path = PACKAGE) -> dict[tuple[str, str], int]:
    """(file, qualified name) -> lines of every function over the limit."""
    found = {}
    for path in sorted(package.rglob("*.py")):
        relative = path.relative_to(package).as_posix()

        def visit(node: ast.AST, prefix: str = "", relative: str = relative) -> None:
            for child in ast.iter_child_nodes(node):
                name = prefix + getattr(child, "name", "")
                if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = child.end_lineno - child.lineno + 1
                    argument_table = relative.startswith("cli/") and name == "add_arguments"
                    if lines > LIMIT and not argument_table:
                        found[(relative, name)] = lines
                    visit(child, name + ".")
                elif isinstance(child, ast.ClassDef):
                    visit(child, name + ".")

        visit(ast.parse(path.read_text(), str(path)))
    return found


def test_no_function_is_longer_than_80_lines():
    long = _long_functions()
    unlisted = {key: n for key, n in long.items() if key not in EXCEPTIONS}
    assert not unlisted, f"functions over {LIMIT} lines: {unlisted}"


def test_every_exception_is_still_needed():
    assert set(EXCEPTIONS) <= set(_long_functions()), "shortened: drop it from EXCEPTIONS"


def test_the_check_finds_a_long_method_and_spares_argument_tables(tmp_path):
    body = "\n".join(f"        x{i} = {i}" for i in range(LIMIT - 1))
    (tmp_path / "mod.py").write_text(f"class A:\n    def long(self):\n{body}\n"
                                     f"    def short(self):\n{body[:-10]}\n")
    (tmp_path / "cli").mkdir()
    (tmp_path / "cli" / "x.py").write_text(f"def add_arguments(p):\n{body}\n        y = 1\n")
    assert _long_functions(tmp_path) == {}  # 80 lines pass; the 81-line table is spared
    (tmp_path / "mod.py").write_text(f"class A:\n    def long(self):\n{body}\n        y = 1\n")
    assert _long_functions(tmp_path) == {("mod.py", "A.long"): LIMIT + 1}
