"""Hooks for :func:`jaxlrl.rl.run_batch`'s ``on_block``: a tqdm progress bar and composition.

The host loop imports none of these; callers compose what they need::

    hook = chain_hooks(progress_bar(), run_checkpointer(ck, cfg, tasks, starts, seeds))
    result = run_batch(mdp, tasks, starts, seeds, cfg, on_block=hook)
"""

from __future__ import annotations

from collections.abc import Callable

from tqdm.auto import tqdm

from jaxlrl.rl.types import BlockEvent

__all__ = ["Hook", "chain_hooks", "progress_bar"]

#: An ``on_block`` hook: called with a :class:`~jaxlrl.rl.BlockEvent` after each block.
Hook = Callable[[BlockEvent], None]


def chain_hooks(*hooks: Hook | None) -> Hook:
    """One hook calling ``hooks`` in order (``None`` entries are skipped)."""
    todo = tuple(h for h in hooks if h is not None)

    def on_block(event: BlockEvent) -> None:
        for hook in todo:
            hook(event)

    return on_block


def progress_bar(desc: str | None = None, **tqdm_kwargs) -> Hook:
    """A hook drawing a tqdm bar over episodes (opened at the first block, closed at the
    last; a resumed run starts the bar at the episodes already done).

    Args:
      desc: bar label (default ``"{B} learners"``).
      **tqdm_kwargs: passed to ``tqdm``.
    """
    bar = None

    def on_block(event: BlockEvent) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(
                total=event.episodes_total,
                initial=event.episodes_before,
                unit="ep",
                desc=desc or f"{event.num_learners} learners",
                **tqdm_kwargs,
            )
        bar.update(event.episodes_done - event.episodes_before)
        if event.episodes_done >= event.episodes_total or event.final:
            bar.close()
            bar = None

    return on_block
