"""The shape of the code: no function in ``jaxlrl/`` or ``experiments/`` is longer than
:data:`MAX_CODE_LINES` code lines (docstrings, blank lines and comment-only lines not
counted), so each reads as one step."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The most code lines one function may have.
MAX_CODE_LINES = 60
#: The trees walked.
TREES = ("jaxlrl", "experiments")


def _docstring_lines(tree: ast.AST) -> set[int]:
    """Line numbers held by the docstrings of the module, its classes and functions."""
    out: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        first = body[0] if body else None
        if (
            isinstance(first, ast.Expr)
            and isinstance(first.value, ast.Constant)
            and isinstance(first.value.value, str)
        ):
            out.update(range(first.lineno, first.end_lineno + 1))
    return out


def long_functions(source: str, name: str = "<src>", limit: int = MAX_CODE_LINES) -> list[str]:
    """``"name:line qualname (n code lines)"`` for each function of ``source`` over
    ``limit`` code lines (nested functions counted in their outer function and on their
    own)."""
    tree = ast.parse(source)
    text = source.splitlines()
    docs = _docstring_lines(tree)
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                qual = prefix + child.name
                n = sum(
                    1
                    for ln in range(child.lineno, child.end_lineno + 1)
                    if ln not in docs
                    and text[ln - 1].strip()
                    and not text[ln - 1].strip().startswith("#")
                )
                if n > limit:
                    found.append(f"{name}:{child.lineno} {qual} ({n} code lines)")
                visit(child, qual + ".")
            elif isinstance(child, ast.ClassDef):
                visit(child, prefix + child.name + ".")
            else:
                visit(child, prefix)

    visit(tree, "")
    return found


def _function(n_code: int) -> str:
    """A function of ``n_code`` code lines (the ``def`` line included), with a docstring,
    comments and blank lines that do not count."""
    body = [f"    x{k} = {k}" for k in range(n_code - 2)]
    return "\n".join(
        [
            "def f():",
            '    """A docstring',
            "",
            '    of three lines."""',
            "    # a comment",
            "",
            *body,
            "    return 0",
            "",
        ]
    )


def test_positive_control_61_lines_caught_60_not():
    assert long_functions(_function(60)) == []
    assert long_functions(_function(61)) == ["<src>:1 f (61 code lines)"]


def test_positive_control_methods_and_nested_functions():
    nested = "class C:\n    def m(self):\n" + "\n".join(
        "        " + line if line else "" for line in _function(61).splitlines()
    )
    found = long_functions(nested)
    assert found == ["<src>:2 C.m (62 code lines)", "<src>:3 C.m.f (61 code lines)"]


def test_no_function_over_60_code_lines():
    found = []
    for tree in TREES:
        for path in sorted((ROOT / tree).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            found += long_functions(path.read_text(encoding="utf-8"), rel)
    listing = "\n".join(found)
    assert not found, f"functions over {MAX_CODE_LINES} code lines:\n{listing}"
