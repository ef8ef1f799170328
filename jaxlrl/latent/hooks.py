"""``on_chunk`` hooks for :func:`jaxlrl.latent.fit.fit`: a tqdm progress bar and composition.

A hook is any callable ``hook(state: FitState)``, called on the host after every jitted
chunk; the checkpoint saver is :func:`jaxlrl.latent.io.fit_checkpointer`::

    with tqdm_progress(cfg) as bar:
        model, info = fit(y, starts, cfg, on_chunk=chain(fit_checkpointer(folder, cfg), bar))
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

import numpy as np
from tqdm.auto import tqdm

from jaxlrl.latent.fit import FitConfig, FitState

__all__ = ["chain", "tqdm_progress"]

Hook = Callable[[FitState], None]


def chain(*hooks: Hook | None) -> Hook:
    """One hook calling each of ``hooks`` in order (``None`` entries are skipped)."""
    live = [h for h in hooks if h is not None]

    def call(st: FitState) -> None:
        for hook in live:
            hook(st)

    return call


@contextlib.contextmanager
def tqdm_progress(cfg: FitConfig, *, desc: str | None = None) -> Iterator[Hook]:
    """A tqdm bar over ``cfg.iters`` iterations (the furthest restart) with the best
    objective so far, as a hook; the bar closes when the block ends."""
    bar = tqdm(total=int(cfg.iters), desc=desc or f"fit {cfg.model}", unit="it")
    shown = 0

    def update(st: FitState) -> None:
        nonlocal shown
        it = int(np.max(np.asarray(st.loop.it)))
        bar.update(it - shown)
        shown = it
        bar.set_postfix(objective=f"{float(np.min(np.asarray(st.loop.value))):.4g}")

    try:
        yield update
    finally:
        bar.close()
