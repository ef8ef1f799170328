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
    DataSource,
    Punch,
    SegmentConfig,
    Skeleton,
    count_punches,
    effector_joint,
    load_dataset,
    load_takes,
    punch_signals,
    segment_report,
)
from jaxlrl.viz.motion import plot_segmentation, plot_stick_figures

__all__ = ["inspect_motion", "inspect_text"]

_PATTERNS = ("high", "middle", "low")


class _Found(NamedTuple):
    skeleton: Skeleton
    takes: list[dict]
    punches: list[dict]
    figures: list[str]
    notes: tuple[str, ...] | list[str] = ()


def _save(fig: Figure, path: Path, figures: list[str]) -> None:
    fig.savefig(path, dpi=80)
    plt.close(fig)
    figures.append(str(path))


def _synthetic(out: Path | None) -> _Found:
    ds = load_dataset(DataSource())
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


def _poses(sk: Skeleton, poses, name: str, fps: float, out: Path | None, found: _Found) -> None:
    sig = punch_signals(sk, poses, fps)
    segs, cands = segment_report(sk, poses, fps, take=name, signals=sig)
    found.takes.append(
        {
            "name": name,
            "frames": len(poses),
            "fps": fps,
            "candidates": [
                {
                    "hand": c.hand,
                    "peak": int(c.peak),
                    "ext": round(c.ext, 4),
                    "fwd": round(c.fwd, 4),
                    "accepted": bool(c.accepted),
                    "reason": c.reason,
                }
                for c in cands
            ],
        }
    )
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
        plot_segmentation(sig, segs, fps=fps, title=name, candidates=cands, cfg=SegmentConfig()),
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


def _skeleton_dict(sk: Skeleton) -> dict:
    """``result["skeleton"]`` of :func:`inspect_motion`."""
    return {
        "name": sk.name,
        "bones": len(sk.bones),
        "joints": sk.n_joints,
        "units": sk.length_unit,
        "angle": sk.angle_unit,
        "format": sk.source_format,
        "unit": sk.unit or f"inch/{sk.length_unit:g}",
        "unit_source": sk.unit_source or f"ASF :units length {sk.length_unit:g}",
        "metres_per_unit": float(sk.to_metres(1.0)),
        "effectors": {s: effector_joint(sk, s) for s in ("left", "right")},
        "forward": list(sk.forward),
        "up": list(sk.up),
    }


def _result(source: str, found: _Found) -> dict:
    """:func:`inspect_motion`'s JSON-ready result from what was found."""
    counts = count_punches(
        [Punch(p["hand"], p["height"], p["start"], p["end"], p["take"]) for p in found.punches]
    )
    return {
        "source": source,
        "skeleton": _skeleton_dict(found.skeleton),
        "channels": list(found.skeleton.channel_names),
        "frames": {t["name"]: t["frames"] for t in found.takes},
        "takes": found.takes,
        "punches": found.punches,
        "counts": counts,
        "figures": found.figures,
        "notes": list(found.notes),
    }


def inspect_motion(
    asf: str | None = None,
    amc: list[str] | None = None,
    *,
    fps: float = 120.0,
    out: str | os.PathLike | None = None,
    synthetic: bool = False,
    bvh: list[str] | None = None,
    units: str | None = None,
    effector: str | None = None,
    up: str | None = None,
    facing: str | None = None,
) -> tuple[dict, Skeleton]:
    """Skeleton, takes and punches of ASF/AMC or BVH files or of the embedded dataset.

    Args:
      asf: ASF skeleton (with ``amc``); ``None`` inspects the embedded dataset.
      amc: AMC takes.
      fps: frame rate of the AMC takes.
      out: write segmentation figures and stick-figure strips here.
      synthetic: inspect the embedded dataset even if files are given.
      bvh: BVH takes of one rig (instead of ``asf``/``amc``; frame rate from the file).
      units, effector, up, facing: the BVH length unit, left-fist joint and rest axes
        (:func:`~jaxlrl.motion.load_bvh_rig`).

    Returns:
      ``(result, skeleton)``: ``result`` is ``{"source", "skeleton", "channels", "frames",
      "takes", "punches", "counts", "figures", "notes"}`` (JSON-ready); each take lists the
      segmenter's ``candidates`` (accepted, or the reason it was rejected).

    Raises:
      JaxlrlError: only one of ``asf`` / ``amc``, or a bad file (named with its line).
    """
    if bvh is not None and (asf is not None or amc is not None):
        raise JaxlrlError("give --bvh or --asf/--amc, not both", field="--bvh")
    if bvh is None and any(v is not None for v in (units, effector, up, facing)):
        raise JaxlrlError(
            "--units, --effector, --up and --facing apply to --bvh input", field="--bvh"
        )
    if (asf is None) != (amc is None):
        raise JaxlrlError(
            "give both --asf and --amc (or neither, for the embedded dataset)", field="--asf/--amc"
        )
    out = Path(out) if out else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if asf is None and bvh is None or synthetic:
        source, found = "synthetic", _synthetic(out)
    else:
        rig = {"units": units, "effector": effector, "up": up, "facing": facing}
        if bvh is not None:
            data, source = DataSource(kind="bvh", bvh=tuple(bvh), **rig), "bvh"
        else:
            data = DataSource(kind="asf_amc", asf=asf, amc=tuple(amc), amc_fps=fps)
            source = "files"
        sk, takes, notes = load_takes(data)
        found = _Found(sk, [], [], [], list(notes))
        for name, poses, rate in takes:
            _poses(sk, poses, name, rate, out, found)
    sk = found.skeleton
    return _result(source, found), sk


def inspect_text(result: dict, skeleton: Skeleton) -> str:
    """The plain-text report of :func:`inspect_motion`'s ``(result, skeleton)``."""
    s = result["skeleton"]
    head = (
        f"skeleton {s['name']}: {s['bones']} bones + root, {skeleton.n_channels} "
        f"channels, units length {s['units']} angle {s['angle']}"
    )
    if skeleton.source_format == "bvh":
        n = sum(b.kind == "joint" for b in skeleton.bones) + 1
        head = (
            f"skeleton {s['name']} (BVH): {n} joints, {skeleton.n_channels} channels, "
            f"unit {s['unit']} ({s['metres_per_unit']:g} m), angle {s['angle']}"
        )
    lines = [head, *result.get("notes", [])]
    bones = {b.name: b for b in skeleton.bones}
    for b in skeleton.bones:
        if b.kind in ("offset", "end"):
            continue
        parent, length = b.parent, b.length
        if b.kind == "joint":  # a BVH joint: its parent joint and OFFSET length
            parent, length = bones[b.parent].parent, bones[b.parent].length
            parent = skeleton.root_name if parent == "root" else parent
        lines.append(
            f"  {b.name:<10} parent {parent:<10} len {length:7.3f}  dofs {' '.join(b.dofs) or '-'}"
        )
    for t in result["takes"]:
        lines.append(f"take {t['name']}: {t['frames']} frames at {t['fps']:g} fps")
        cands = t.get("candidates", [])
        if cands:
            why: dict[str, int] = {}
            for c in cands:
                if not c["accepted"]:
                    why[c["reason"]] = why.get(c["reason"], 0) + 1
            lines.append(
                f"  candidates {len(cands)}: {len(cands) - sum(why.values())} punches"
                + "".join(f", {n} rejected ({r})" for r, n in sorted(why.items()))
            )
    lines.append(f"punches: {len(result['punches'])}")
    for h in ("left", "right"):
        lines.append(f"  {h:<5} " + "  ".join(f"{k} {v}" for k, v in result["counts"][h].items()))
    lines += [f"wrote {f}" for f in result["figures"]]
    return "\n".join(lines)
