"""The generality benchmark's captures, built without downloads (input of
``experiments/generality.py``; not an algorithm).

Each capture is a :class:`~jaxlrl.motion.DataSource` the library reads like a user's file:

- ``cmu13_17``, ``cmu13_18``, ``cmu13``: CMU subject 13's two boxing takes alone and together
  (ASF/AMC, 120 fps);
- ``cmu13_bvh``: both takes re-rigged as another BVH rig (``_rerig.py``: Mixamo-style joint
  names, centimetres, ``Zrotation Xrotation Yrotation``, 60 fps) whose ``Frames:`` header
  is one short of its rows (a header off by one: read with a warning);
- ``cmu13_turning``: both takes with the whole body's yaw turning slowly through the take
  (one and a half turns per take; AMC files written beside the BVH);
- ``embedded_seed1``, ``embedded_seed2``: the generator with other seeds;
- ``embedded_scale0.85``, ``embedded_scale1.15``: other body proportions;
- ``embedded_speed0.5``, ``embedded_speed2``: slower and faster punches.

The CMU captures need ``$JAXLRL_CMU_DIR`` (``jaxlrl.paths.cmu_dir``); without it they are
left out and :func:`captures` says so in each skipped capture's ``skipped``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from _rerig import write_rerigged_bvh

from jaxlrl import motion
from jaxlrl.paths import cmu_dir

#: CMU subject 13's boxing takes.
TAKES = ("13_17", "13_18")
#: Turns of the whole body's yaw over each take of ``cmu13_turning``.
TURNS = 1.5


class Capture(NamedTuple):
    """One capture of the benchmark.

    Attributes:
      name: short name (``generality.json``'s key).
      source: the :class:`~jaxlrl.motion.DataSource` (``None`` when skipped).
      what: one line saying what it is.
      skipped: why it was left out (``""`` when it is there).
    """

    name: str
    source: motion.DataSource | None
    what: str
    skipped: str = ""


def _embedded() -> list[Capture]:
    out = []
    for seed in (1, 2):
        src = motion.DataSource(seed=seed)
        out.append(Capture(f"embedded_seed{seed}", src, f"embedded generator, seed {seed}"))
    for scale in (0.85, 1.15):
        src = motion.DataSource(scale=scale)
        out.append(
            Capture(f"embedded_scale{scale:g}", src, f"embedded generator, body × {scale:g}")
        )
    for speed in (0.5, 2.0):
        src = motion.DataSource(speed=speed)
        out.append(
            Capture(f"embedded_speed{speed:g}", src, f"embedded generator, speed × {speed:g}")
        )
    return out


def _cmu(work: Path, d: Path) -> list[Capture]:
    asf = str(d / "13.asf")
    amc = {t: str(d / f"{t}.amc") for t in TAKES}
    out = [
        Capture(f"cmu{t}", motion.DataSource(kind="asf_amc", asf=asf, amc=(amc[t],)), f"CMU {t}")
        for t in TAKES
    ]
    out.append(
        Capture(
            "cmu13",
            motion.DataSource(kind="asf_amc", asf=asf, amc=tuple(amc.values())),
            "CMU 13_17 and 13_18",
        )
    )
    sk = motion.load_asf(asf)
    bvhs, turned = [], []
    for t in TAKES:
        poses = motion.load_amc(amc[t], sk)
        path = work / f"{t}_rerig.bvh"
        write_rerigged_bvh(path, sk, poses, unit="cm", order="ZXY", step=2, header_offset=-1)
        bvhs.append(str(path))
        theta = np.linspace(0.0, 2 * np.pi * TURNS, len(poses))
        path = work / f"{t}_turning.amc"
        motion.save_amc(path, sk, motion.turn_heading(sk, motion.unwrap_root(sk, poses), theta))
        turned.append(str(path))
    out.append(
        Capture(
            "cmu13_bvh",
            motion.DataSource(kind="bvh", bvh=tuple(bvhs)),
            "CMU 13 re-rigged as BVH: Mixamo-style names, cm, ZXY channels, 60 fps, "
            "'Frames:' one short of the rows",
        )
    )
    out.append(
        Capture(
            "cmu13_turning",
            motion.DataSource(kind="asf_amc", asf=asf, amc=tuple(turned)),
            f"CMU 13 with the body's yaw turning {TURNS:g} times through each take",
        )
    )
    return out


def captures(work: str | os.PathLike, *, cmu: str | os.PathLike | None = None) -> list[Capture]:
    """Every capture of the generality benchmark, in a fixed order.

    Args:
      work: a folder for the files the derived captures need (re-rigged BVH, turned AMC);
        created if missing.
      cmu: the CMU subject-13 folder (default: ``jaxlrl.paths.cmu_dir()``).

    Returns:
      the :class:`Capture` list; CMU ones carry ``skipped`` when the files are missing.
    """
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    d = Path(cmu) if cmu is not None else cmu_dir()
    missing = [f for f in ["13.asf", *(f"{t}.amc" for t in TAKES)] if not (d / f).is_file()]
    if missing:
        why = f"CMU files missing ({', '.join(missing)}; set $JAXLRL_CMU_DIR)"
        names = [f"cmu{t}" for t in TAKES] + ["cmu13", "cmu13_bvh", "cmu13_turning"]
        cmu_caps = [Capture(n, None, "CMU subject 13", why) for n in names]
    else:
        cmu_caps = _cmu(work, d)
    return cmu_caps + _embedded()


def datasets(work: str | os.PathLike, **kw) -> dict[str, motion.Dataset]:
    """``{name: dataset}`` of every capture that is there (:func:`jaxlrl.motion.load_dataset`)."""
    return {c.name: motion.load_dataset(c.source) for c in captures(work, **kw) if c.source}


#: The sweep spec's data keys of each source kind (``jaxlrl.sweep``'s ``[[data]]`` tables).
_SPEC_KEYS = {
    "embedded": ("seed", "variations", "frames", "scale", "speed"),
    "asf_amc": ("asf", "amc", "amc_fps", "fps", "mirror"),
    "bvh": ("bvh", "units", "effector", "up", "facing", "fps", "mirror"),
}
#: Keys a sweep data table states even at their defaults.
_ALWAYS = frozenset({"seed", "variations", "frames", "asf", "amc", "bvh"})


def data_entry(capture: Capture) -> dict:
    """The capture as a sweep spec's ``[[data]]`` table (``name``, ``source`` = the source's
    kind, its settings; a setting at the source's default left out unless it names the
    data): the same :class:`~jaxlrl.motion.DataSource` again when the sweep reads it."""
    src = capture.source.to_dict()
    default = motion.DataSource().to_dict()
    kind = src["kind"]
    entry = {"name": capture.name, "source": kind}
    for key in _SPEC_KEYS[kind]:
        if key in _ALWAYS or src[key] != default[key]:
            entry[key] = src[key]
    return entry
