"""The walkthrough notebook executes top to bottom (small mode) and shows its figures."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

NOTEBOOKS = Path(__file__).resolve().parent.parent / "notebooks"


@pytest.mark.slow
def test_walkthrough_executes_with_figures(tmp_path):
    spec = importlib.util.spec_from_file_location("nb_execute", NOTEBOOKS / "execute.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.execute(NOTEBOOKS / "walkthrough.py", tmp_path / "walkthrough.ipynb", small=True)
    import nbformat

    nb = nbformat.read(out, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.get("execution_count") for c in code)
    errors = [o for c in code for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    images = [o for c in code for o in c.get("outputs", []) if "image/png" in o.get("data", {})]
    assert len(images) >= 5, "expected the data strip, latent map, paths, curves and punch"
    text = "".join(o.get("text", "") for c in code for o in c.get("outputs", []))
    assert "success" in text and "objective" in text
