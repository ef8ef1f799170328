"""Execute a jupytext notebook and write the ``.ipynb`` with its outputs (figures included).

Usage: ``python notebooks/execute.py [notebooks/walkthrough.py] [--small] [--out FILE]``.
``--small`` sets ``JAXLRL_NOTEBOOK_SMALL=1`` (what CI runs). Without ``--out`` the executed
notebook is written next to the source as ``<name>.ipynb``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


def execute(source: Path, out: Path | None, *, small: bool, timeout: int = 900) -> Path:
    import jupytext
    import nbformat
    from nbclient import NotebookClient

    if small:
        os.environ["JAXLRL_NOTEBOOK_SMALL"] = "1"
    nb = jupytext.read(source)
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    client = NotebookClient(
        nb,
        timeout=timeout,
        kernel_name="python3",
        resources={"metadata": {"path": str(source.parent)}},
    )
    # the kernel must use its inline backend: an inherited MPLBACKEND=Agg (set by the CLI
    # and the test suite) would leave the notebook without figures
    saved = os.environ.pop("MPLBACKEND", None)
    try:
        client.execute()
    finally:
        if saved is not None:
            os.environ["MPLBACKEND"] = saved
    for cell in nb.cells:  # tqdm's notebook warning names this machine's install path
        if cell.cell_type == "code":
            cell.outputs = [o for o in cell.outputs if not _tqdm_warning(o)]
    out = out or source.with_suffix(".ipynb")
    nbformat.write(nb, out)
    return out


def _tqdm_warning(output) -> bool:
    text = "".join(output.get("text", ""))
    return output.get("name") == "stderr" and "TqdmWarning" in text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("source", nargs="?", default=str(Path(__file__).with_name("walkthrough.py")))
    p.add_argument("--small", action="store_true")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    path = execute(Path(args.source), Path(args.out) if args.out else None, small=args.small)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
