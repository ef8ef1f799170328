"""Motion data at a glance (``jaxlrl inspect``): skeleton, takes and the punches the
segmenter finds, with optional segmentation figures and stick-figure strips.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion import (
    Punch,
    Skeleton,
    count_punches,
    load_amc,
    load_asf,
    make_punching_dataset,
    punch_signals,
    segment_punches,
    unwrap_root,
)
from jaxlrl.viz.motion import plot_segmentation, plot_stick_figures

__all__ = ["inspect_motion", "inspect_text"]

_PATTERNS = ("high", "middle", "low")


class _Found(NamedTuple):
    skeleton: Skeleton
    takes: list[dict]
    punches: list[dict]
    figures: list[str]


def _save(fig: Figure, path: Path, figures: list[str]) -> None:
    fig.savefig(path, dpi=80)
    plt.close(fig)
    figures.append(str(path))


def _synthetic(out: Path | None) -> _Found:
    ds = make_punching_dataset()
    punches, figures = [], []
    for p, (s, lab) in enumerate(zip(ds.sequences(), ds.labels)):
        start = int(ds.seq_starts[p])
        punches.append(
            {
                "hand": lab["hand"],
                "height": lab["pattern"],
                "start": start,
                "end": start + len(s),
                "take": "synthetic",
            }
        )
    takes = [
        {"name": "synthetic", "frames": ds.n_frames, "fps": ds.fps, "sequences": ds.n_sequences}
    ]
    if out is not None:
        fig, axes = plt.subplots(3, 1, figsize=(15, 9))
        for ax, pat in zip(axes, _PATTERNS):
            i = next(i for i, lab in enumerate(ds.labels) if lab["pattern"] == pat)
            plot_stick_figures(
                ds.skeleton,
                ds.sequences()[i],
                n=10,
                ax=ax,
                title=f"{pat} punch ({ds.labels[i]['source']})",
            )
        _save(fig, out / "synthetic_strips.png", figures)
    return _Found(ds.skeleton, takes, punches, figures)


def _take(sk: Skeleton, amc: str, fps: float, out: Path | None, found: _Found) -> None:
    poses = unwrap_root(sk, load_amc(amc, sk))
    name = Path(amc).stem
    sig = punch_signals(sk, poses, fps)
    segs = segment_punches(sk, poses, fps, take=name, signals=sig)
    found.takes.append({"name": name, "frames": len(poses), "fps": fps})
    found.punches.extend(
        {
            "hand": p.hand,
            "height": p.height,
            "start": int(p.start),
            "end": int(p.end),
            "take": name,
            "peak": int(p.peak),
        }
        for p in segs
    )
    if out is None:
        return
    _save(
        plot_segmentation(sig, segs, fps=fps, title=name),
        out / f"{name}_segmentation.png",
        found.figures,
    )
    if segs:
        p = segs[0]
        fig = plot_stick_figures(
            sk,
            poses[p.start : p.end],
            n=10,
            title=f"{name} {p.hand} {p.height} punch, frames {p.start}-{p.end}",
        )
        _save(fig, out / f"{name}_strip.png", found.figures)


def inspect_motion(
    asf: str | None = None,
    amc: list[str] | None = None,
    *,
    fps: float = 120.0,
    out: str | os.PathLike | None = None,
    synthetic: bool = False,
) -> tuple[dict, Skeleton]:
    """Skeleton, takes and punches of ASF/AMC files or of the embedded dataset.

    Args:
      asf: ASF skeleton (with ``amc``); ``None`` inspects the embedded dataset.
      amc: AMC takes.
      fps: frame rate of the AMC takes.
      out: write segmentation figures and stick-figure strips here.
      synthetic: inspect the embedded dataset even if files are given.

    Returns:
      ``(result, skeleton)``: ``result`` is ``{"source", "skeleton", "channels", "frames",
      "takes", "punches", "counts", "figures"}`` (JSON-ready).

    Raises:
      JaxlrlError: only one of ``asf`` / ``amc``, or a bad file (named with its line).
    """
    if (asf is None) != (amc is None):
        raise JaxlrlError(
            "give both --asf and --amc (or neither, for the embedded dataset)", field="--asf/--amc"
        )
    out = Path(out) if out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if asf is None or synthetic:
        source, found = "synthetic", _synthetic(out)
    else:
        source, sk = "files", load_asf(asf)
        found = _Found(sk, [], [], [])
        for take in amc:
            _take(sk, take, fps, out, found)
    sk = found.skeleton
    counts = count_punches(
        [Punch(p["hand"], p["height"], p["start"], p["end"], p["take"]) for p in found.punches]
    )
    return {
        "source": source,
        "skeleton": {
            "name": sk.name,
            "bones": len(sk.bones),
            "joints": sk.n_joints,
            "units": sk.length_unit,
            "angle": sk.angle_unit,
        },
        "channels": list(sk.channel_names),
        "frames": {t["name"]: t["frames"] for t in found.takes},
        "takes": found.takes,
        "punches": found.punches,
        "counts": counts,
        "figures": found.figures,
    }, sk


def inspect_text(result: dict, skeleton: Skeleton) -> str:
    """The plain-text report of :func:`inspect_motion`'s ``(result, skeleton)``."""
    s = result["skeleton"]
    head = (
        f"skeleton {s['name']}: {s['bones']} bones + root, {skeleton.n_channels} "
        f"channels, units length {s['units']} angle {s['angle']}"
    )
    lines = [head]
    for b in skeleton.bones:
        lines.append(
            f"  {b.name:<10} parent {b.parent:<10} len {b.length:7.3f}  dofs "
            f"{' '.join(b.dofs) or '-'}"
        )
    for t in result["takes"]:
        lines.append(f"take {t['name']}: {t['frames']} frames at {t['fps']:g} fps")
    lines.append(f"punches: {len(result['punches'])}")
    for h in ("left", "right"):
        lines.append(f"  {h:<5} " + "  ".join(f"{k} {v}" for k, v in result["counts"][h].items()))
    lines += [f"wrote {f}" for f in result["figures"]]
    return "\n".join(lines)
