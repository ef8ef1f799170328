"""No private name crosses a module boundary through an import, and no test module imports
another: read from the source with ``ast`` (nothing is imported), over the package, the
experiments, the tests and the notebooks' sources.

A name is private when it starts with one underscore (``_helper``; dunders such as
``__version__`` are not). ``from m import _helper`` anywhere — at top level or inside a
function — is a violation."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("jaxlrl", "experiments", "tests", "notebooks")


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def find_private_imports(source: str, where: str) -> list[str]:
    """``where:line from module import _name`` for every private name ``source`` imports."""
    found = []
    for node in ast.walk(ast.parse(source, filename=where)):
        if isinstance(node, ast.ImportFrom):
            found += [
                f"{where}:{node.lineno} from {'.' * node.level}{node.module or ''} import {a.name}"
                for a in node.names
                if _private(a.name)
            ]
    return found


#: The test modules (``tests/test_*.py`` and ``conftest``, by name; helpers such as
#: ``tests/corridor.py`` are shared on purpose).
TEST_MODULES = frozenset(
    p.stem for p in (ROOT / "tests").glob("*.py") if p.stem.startswith("test_")
) | {"conftest"}


#: The namedtuple API (``_fields``, ``_replace`` …): public despite the underscore.
NAMEDTUPLE_API = frozenset({"_fields", "_replace", "_asdict", "_make", "_field_defaults"})


def find_private_attributes(source: str, where: str) -> list[str]:
    """``where:line alias._name`` for every private attribute read through a name that an
    import of ``jaxlrl`` bound in ``source`` (``from jaxlrl.rl import dp`` … ``dp._solve``)."""
    tree = ast.parse(source, filename=where)
    bound = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            bound |= {
                (a.asname or a.name.split(".")[0])
                for a in node.names
                if a.name.startswith("jaxlrl")
            }
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jaxlrl"):
            bound |= {a.asname or a.name for a in node.names}
    return [
        f"{where}:{node.lineno} {ast.unparse(node)}"
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute)
        and _private(node.attr)
        and node.attr not in NAMEDTUPLE_API
        and isinstance(node.value, (ast.Name, ast.Attribute))
        and ast.unparse(node.value).split(".")[0] in bound
    ]


def find_test_imports(source: str, where: str) -> list[str]:
    """``where:line`` of every import of a test module (one of :data:`TEST_MODULES`, or
    anything under ``tests.``)."""
    found = []
    for node in ast.walk(ast.parse(source, filename=where)):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        for name in names:
            if name in TEST_MODULES or name.startswith("tests."):
                found.append(f"{where}:{node.lineno} imports {name}")
    return found


def _sources():
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            yield path.read_text(), str(path.relative_to(ROOT))


def test_checks_catch_a_private_import_and_a_test_import():
    """Positive controls: the checks see what they are meant to see (and nothing else)."""
    bad = "from jaxlrl.latent.kernels import _rbf_gram_bwd\ndef f():\n    from .x import _y\n"
    assert find_private_imports(bad, "m.py") == [
        "m.py:1 from jaxlrl.latent.kernels import _rbf_gram_bwd",
        "m.py:3 from .x import _y",
    ]
    ok = "from jaxlrl import __version__\nfrom jaxlrl.pipeline import plan as _plan_module\n"
    assert find_private_imports(ok, "m.py") == []
    assert find_test_imports("import test_plan\nfrom tests.conftest import x\n", "t.py") == [
        "t.py:1 imports test_plan",
        "t.py:2 imports tests.conftest",
    ]
    assert find_test_imports("from jax import test_util\nimport jax.test_util\n", "t.py") == []
    reach = "from jaxlrl.rl import dp\nimport jaxlrl.sweep.cells\nx = dp._solve\n"
    reach += "y = jaxlrl.sweep.cells._lock\nz = dp.Params._fields\nw = np._core\n"
    assert find_private_attributes(reach, "m.py") == [
        "m.py:3 dp._solve",
        "m.py:4 jaxlrl.sweep.cells._lock",
    ]


def test_no_private_name_is_imported_across_modules():
    found = [hit for source, where in _sources() for hit in find_private_imports(source, where)]
    assert found == [], "\n".join(found)


def test_no_private_name_is_read_across_modules():
    found = [hit for source, where in _sources() for hit in find_private_attributes(source, where)]
    assert found == [], "\n".join(found)


def test_no_test_module_imports_another():
    found = [
        hit
        for source, where in _sources()
        if where.startswith("tests/")
        for hit in find_test_imports(source, where)
    ]
    assert found == [], "\n".join(found)
