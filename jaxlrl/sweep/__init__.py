"""Studies as sweeps: a TOML spec of axes (data, models and fit settings, tasks, learner and
reward overrides, grids) expanded into cells (a fit followed by a plan), run as Ray Core
tasks on this machine or a cluster, with shared fits, retries that resume from the cells'
checkpoints, plans split into task slices across nodes and merged, and the results as
``sweep.json`` / ``sweep.csv`` / ``sweep.png`` / ``report.html``.

* :mod:`~jaxlrl.sweep.spec` — the spec format and its parser (no JAX);
* :mod:`~jaxlrl.sweep.boundary` — the one module that calls the pipeline;
* :mod:`~jaxlrl.sweep.cells` — what one task runs, the sweep folder's layout;
* :mod:`~jaxlrl.sweep.driver` — the Ray driver (and the serial reference runner);
* :mod:`~jaxlrl.sweep.results` — sweep.json, sweep.csv, the figure, report.html.

Ray is imported only when a sweep runs (the ``cluster`` extra).
"""

from jaxlrl.sweep.cells import attempts, read_status, setup_worker
from jaxlrl.sweep.driver import INSTALL_HINT, run_serial, run_sweep, worker_env
from jaxlrl.sweep.results import write_results
from jaxlrl.sweep.spec import AXES, Cell, FitJob, SweepSpec, load_sweep_spec, parse_sweep_text

__all__ = [
    "AXES",
    "INSTALL_HINT",
    "Cell",
    "FitJob",
    "SweepSpec",
    "attempts",
    "load_sweep_spec",
    "parse_sweep_text",
    "read_status",
    "run_serial",
    "run_sweep",
    "setup_worker",
    "worker_env",
    "write_results",
]
