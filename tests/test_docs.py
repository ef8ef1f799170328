"""The README and docs/: generated blocks match the results JSON, links resolve, the entry point.

Every table and measured number in ``README.md`` and ``docs/*.md`` sits in a block that
``experiments/tables.py`` writes from ``experiments/results/*.json``; these tests fail when a
committed block differs from what that command writes, and show (positive controls) that a
changed number or a changed JSON value is caught.
"""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TABLES = ROOT / "experiments" / "tables.py"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.fixture(scope="module")
def tables():
    spec = importlib.util.spec_from_file_location("jaxlrl_docs_tables", TABLES)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_generated_blocks_match_the_results_json():
    r = subprocess.run(
        [sys.executable, str(TABLES), "--check"], capture_output=True, text=True, cwd=ROOT
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_every_block_is_known_and_every_generator_is_used(tables):
    used = set()
    for path in DOCS:
        text = path.read_text()
        begins = re.findall(r"<!-- BEGIN generated:([a-z0-9_]+) -->", text)
        ends = re.findall(r"<!-- END generated:([a-z0-9_]+) -->", text)
        assert begins == ends, f"{path.name}: unbalanced generated markers"
        assert len(tables.BLOCK.findall(text)) == len(begins), f"{path.name}: malformed block"
        unknown = set(begins) - set(tables.BLOCKS)
        assert not unknown, f"{path.name}: unknown generated blocks {unknown}"
        used |= set(begins)
    assert used == set(tables.BLOCKS), f"generators no document uses: {set(tables.BLOCKS) - used}"


def test_a_changed_number_in_a_block_is_caught(tables):
    readme = (ROOT / "README.md").read_text()
    m = tables.BLOCK.search(readme)
    body = m["body"]
    digit = re.search(r"\d", body.split("\n", 2)[2])  # a digit in the first data row
    assert digit is not None
    at = m.start("body") + len(body.split("\n", 2)[0]) + len(body.split("\n", 2)[1]) + 2
    at += digit.start()
    wrong = readme[:at] + str((int(readme[at]) + 1) % 10) + readme[at + 1 :]
    assert tables.render(wrong) == readme
    assert tables.stale_blocks(wrong, tables.render(wrong)) == [m["name"]]


def test_a_changed_json_value_changes_its_block(tables, monkeypatch):
    parity = dict(tables.load("native_parity"))
    before = tables.BLOCKS["native_parity"]()
    assert f"{parity['learners_q_nonfinite']} of them inf/NaN" in before
    parity["learners_q_nonfinite"] += 1
    real = tables.load
    monkeypatch.setattr(tables, "load", lambda n: parity if n == "native_parity" else real(n))
    assert tables.BLOCKS["native_parity"]() != before


def test_native_parity_counts_are_the_jsons(tables):
    parity = tables.load("native_parity")
    bench = (ROOT / "docs" / "benchmarks.md").read_text()
    assert (
        f"{parity['learners_q_above_1e6']} of {parity['learners']} learners reached |Q| > 10⁶, "
        f"{parity['learners_q_nonfinite']} of them inf/NaN"
    ) in bench


def test_readme_is_an_entry_point_and_its_test_command_is_what_ci_runs():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines (at most 200)"
    text = "\n".join(lines)
    demo, test = re.findall(r"```bash\n(.+?)\n```", text.split("## Two commands", 1)[1])[:2]
    setup = "python3 -m venv .venv && .venv/bin/pip install -e '.[dev]'"
    assert demo == f"{setup} && .venv/bin/jaxlrl demo"
    assert test == f"{setup} && .venv/bin/python -m pytest -q"
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test in ci, ".ci/run does not run the README's test command"


def test_relative_links_resolve_and_no_machine_paths():
    for path in DOCS:
        text = path.read_text()
        assert "/work/" not in text, f"{path.name}: a machine-specific path"
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            file = (path.parent / target.split("#", 1)[0]).resolve()
            assert file.exists(), f"{path.name}: link to missing {target}"
