"""Where motion data comes from: one :class:`DataSource` value and one :func:`load_dataset`.

A source is the embedded generator, the takes of an ASF skeleton (AMC files, or joint-angle
CSV files: :data:`TAKE_READERS` picks the reader by suffix) or BVH takes (with the rig
options a BVH needs: unit, effector, up and facing axes). :func:`load_takes` reads a file source's
continuous takes (what ``jaxlrl inspect`` shows); :func:`load_dataset` segments them into
punches (:func:`~jaxlrl.motion.segment.punches_dataset`) or runs the generator. ``fit``,
``plan``, ``demo`` and ``inspect`` all read data through here, so a new input format is one
loader here (a new take format of an ASF skeleton: one entry of :data:`TAKE_READERS`) and its
parser module.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from jaxlrl.errors import JaxlrlError, in_file
from jaxlrl.motion.amc import load_amc
from jaxlrl.motion.angles_csv import load_angles_csv
from jaxlrl.motion.asf import load_asf
from jaxlrl.motion.bvh import load_bvh_rig
from jaxlrl.motion.dataset import Dataset
from jaxlrl.motion.rig import AXES, BVH_UNITS
from jaxlrl.motion.root import unwrap_root
from jaxlrl.motion.segment import SegmentConfig, punches_dataset
from jaxlrl.motion.skeleton import Skeleton
from jaxlrl.motion.synth import make_punching_dataset

__all__ = [
    "KINDS",
    "DataSource",
    "Takes",
    "load_bvh_punches",
    "load_cmu_punches",
    "load_dataset",
    "load_takes",
]

#: Kinds of source.
KINDS = ("embedded", "asf_amc", "bvh")
#: Frame rate of ASF/AMC takes unless stated (CMU captures at 120 fps; AMC has no header).
AMC_FPS = 120.0


@dataclasses.dataclass(frozen=True)
class DataSource:
    """Static description of a dataset's origin (hashable; saved in ``config.json``).

    Attributes:
      kind: ``"embedded"`` (the procedural generator), ``"asf_amc"`` or ``"bvh"``.
      asf: the ASF skeleton (``asf_amc``).
      amc: the skeleton's takes (``asf_amc``), at ``amc_fps``: AMC files, or joint-angle
        CSV files (suffix ``.csv``; :mod:`jaxlrl.motion.angles_csv`).
      bvh: BVH takes of one rig (``bvh``); each file's ``Frame Time`` gives its rate.
      amc_fps: frame rate of the AMC takes.
      units, effector, up, facing: BVH rig options (:func:`~jaxlrl.motion.load_bvh_rig`;
        ``None``: inferred / found by name / detected).
      seed, variations, frames: the generator's seed, sequences per pattern and nominal
        frames per sequence (``embedded``).
      scale, speed: the generator's body size and speed (``embedded``; 1: as designed).
      fps: the dataset's frame rate (file takes are resampled to it).
      mirror: mirror right-hand punches onto the left (file takes).
    """

    kind: str = "embedded"
    asf: str | None = None
    amc: tuple[str, ...] = ()
    bvh: tuple[str, ...] = ()
    amc_fps: float = AMC_FPS
    units: str | None = None
    effector: str | None = None
    up: str | None = None
    facing: str | None = None
    seed: int = 0
    variations: int = 10
    frames: int = 40
    scale: float = 1.0
    speed: float = 1.0
    fps: float = 30.0
    mirror: bool = True

    def __post_init__(self):
        object.__setattr__(self, "amc", tuple(str(a) for a in self.amc))
        object.__setattr__(self, "bvh", tuple(str(b) for b in self.bvh))
        if self.asf is not None:
            object.__setattr__(self, "asf", str(self.asf))
        self._check()

    def _check(self) -> None:
        if self.kind not in KINDS:
            raise JaxlrlError(
                f"expected one of {', '.join(KINDS)}, got {self.kind!r}", field="data.kind"
            )
        if self.kind == "asf_amc" and (not self.asf or not self.amc):
            raise JaxlrlError(
                "an ASF/AMC source needs an ASF file and at least one AMC file",
                field="data.asf/amc",
            )
        if self.kind == "bvh" and not self.bvh:
            raise JaxlrlError("a BVH source needs at least one BVH file", field="data.bvh")
        self._check_rig()
        for name in ("amc_fps", "scale", "speed", "fps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise JaxlrlError(f"expected a positive number, got {v!r}", field=f"data.{name}")
            if v <= 0:
                raise JaxlrlError(f"expected a positive number, got {v!r}", field=f"data.{name}")
        for name in ("variations", "frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise JaxlrlError(f"expected a positive integer, got {v!r}", field=f"data.{name}")

    def _check_rig(self) -> None:
        """The BVH rig options: only on a BVH source, each one of its choices."""
        rig = {"units": self.units, "effector": self.effector, "up": self.up}
        rig["facing"] = self.facing
        if self.kind != "bvh" and any(v is not None for v in rig.values()):
            given = ", ".join(k for k, v in rig.items() if v is not None)
            raise JaxlrlError(f"{given}: BVH rig options need a BVH source", field="data.kind")
        if self.units is not None and self.units not in BVH_UNITS:
            raise JaxlrlError(
                f"expected one of {', '.join(BVH_UNITS)}, got {self.units!r}", field="data.units"
            )
        for name in ("up", "facing"):
            v = getattr(self, name)
            if v is not None and v not in AXES:
                raise JaxlrlError(
                    f"expected one of {', '.join(AXES)}, got {v!r}", field=f"data.{name}"
                )

    # ---- serialisation ------------------------------------------------------------------
    def to_dict(self) -> dict:
        """JSON-ready dict (inverse: :meth:`from_dict`)."""
        d = dataclasses.asdict(self)
        d["amc"], d["bvh"] = list(self.amc), list(self.bvh)
        return d

    @classmethod
    def from_dict(cls, d: Any, *, file: str | os.PathLike | None = None) -> DataSource:
        """A source from :meth:`to_dict` output (missing keys: the defaults).

        Raises:
          JaxlrlError: not a table, unknown keys (named), or bad values.
        """
        if not isinstance(d, dict):
            raise JaxlrlError(f"expected a table of data settings, got {d!r:.80}", file=file)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise JaxlrlError(f"unknown data setting(s) {unknown}", file=file, field="data")
        d = dict(d)
        for key in ("amc", "bvh"):
            if key in d:
                if not isinstance(d[key], (list, tuple)) or not all(
                    isinstance(p, str) for p in d[key]
                ):
                    raise JaxlrlError(
                        "expected a list of file names", file=file, field=f"data.{key}"
                    )
                d[key] = tuple(d[key])
        with in_file(file):
            return cls(**d)

    @property
    def files(self) -> tuple[str, ...]:
        """Every input file the source names."""
        return ((self.asf,) if self.asf else ()) + self.amc + self.bvh


class Takes(NamedTuple):
    """A file source's continuous takes, read.

    Attributes:
      skeleton: the rig.
      takes: ``(name, poses [N, D] with unwrapped root angles, frame rate)`` per take.
      notes: what was declared, inferred or detected (BVH: unit, effector, axes, warnings).
    """

    skeleton: Skeleton
    takes: list[tuple[str, np.ndarray, float]]
    notes: tuple[str, ...]


#: Readers of an ASF skeleton's takes by file suffix (lower case); any other suffix: AMC.
TAKE_READERS = {".csv": load_angles_csv}


def _take_reader(path: str):
    """The reader of one take of an ``asf_amc`` source, chosen by its file's suffix."""
    return TAKE_READERS.get(Path(path).suffix.lower(), load_amc)


def _exists(paths: Sequence[str], field: str) -> None:
    for f in paths:
        if Path(f).is_dir():
            raise JaxlrlError("is a folder; expected a file", file=f, field=field)
        if not Path(f).is_file():
            raise JaxlrlError("file not found", file=f, field=field)


def load_takes(source: DataSource) -> Takes:
    """The continuous takes of an ``asf_amc`` or ``bvh`` source.

    Raises:
      JaxlrlError: an embedded source (it has no takes), a missing or bad file, or BVH files
        of different hierarchies.
    """
    if source.kind == "asf_amc":
        _exists([source.asf, *source.amc], "--asf/--amc")
        sk = load_asf(source.asf)
        takes = [
            (Path(p).stem, unwrap_root(sk, _take_reader(p)(p, sk)), source.amc_fps)
            for p in source.amc
        ]
        return Takes(sk, takes, ())
    if source.kind != "bvh":
        raise JaxlrlError("the embedded generator has no takes to read", field="data.kind")
    _exists(source.bvh, "--bvh")
    takes, sk, notes = [], None, ()
    for path in source.bvh:
        take = load_bvh_rig(
            path, units=source.units, effector=source.effector, up=source.up, facing=source.facing
        )
        if sk is None:
            sk, notes = take.skeleton, take.notes
        elif take.skeleton.channel_names != sk.channel_names or take.skeleton.bones != sk.bones:
            raise JaxlrlError(
                f"hierarchy differs from {Path(source.bvh[0]).name}'s (one rig per fit)",
                file=path,
            )
        else:
            notes += tuple(n for n in take.notes if n.startswith("warning:"))
        takes.append((Path(path).stem, unwrap_root(sk, take.poses), take.fps))
    return Takes(sk, takes, notes)


def load_dataset(source: DataSource, *, cfg: SegmentConfig | None = None) -> Dataset:
    """The :class:`~jaxlrl.motion.Dataset` a source names: the generator's sequences, or the
    punches found in the takes (resampled to ``source.fps``, body frame, right punches
    mirrored when ``source.mirror``), with the loader's notes.

    Raises:
      JaxlrlError: a bad source or file (named), or takes without a punch.
    """
    if not isinstance(source, DataSource):
        raise JaxlrlError(f"expected a DataSource, got {source!r:.80}", field="data")
    if source.kind == "embedded":
        return make_punching_dataset(
            seed=source.seed,
            n_variations=source.variations,
            n_frames=source.frames,
            scale=source.scale,
            speed=source.speed,
        )
    sk, takes, notes = load_takes(source)
    ds = punches_dataset(
        sk,
        takes,
        fps=source.fps,
        mirror=source.mirror,
        cfg=SegmentConfig() if cfg is None else cfg,
        file=source.files[0],
    )
    return dataclasses.replace(ds, notes=tuple(notes))


def load_cmu_punches(
    asf: str | os.PathLike,
    amcs: Sequence[str | os.PathLike],
    *,
    fps: float = 30.0,
    mirror: bool = True,
    source_fps: float = AMC_FPS,
    cfg: SegmentConfig | None = None,
) -> Dataset:
    """:func:`load_dataset` of ASF/AMC takes (``source_fps`` each): punches segmented,
    resampled to ``fps``, in the body frame, right punches mirrored."""
    src = DataSource(
        kind="asf_amc",
        asf=str(asf),
        amc=tuple(str(a) for a in amcs),
        amc_fps=source_fps,
        fps=fps,
        mirror=mirror,
    )
    return load_dataset(src, cfg=cfg)


def load_bvh_punches(
    paths: Sequence[str | os.PathLike],
    *,
    units: str | None = None,
    effector: str | None = None,
    up: str | None = None,
    facing: str | None = None,
    fps: float = 30.0,
    mirror: bool = True,
    cfg: SegmentConfig | None = None,
) -> tuple[Dataset, tuple[str, ...]]:
    """:func:`load_dataset` of BVH takes of one rig; returns ``(dataset, notes)``."""
    if not paths:
        raise JaxlrlError("expected at least one BVH file", field="--bvh")
    src = DataSource(
        kind="bvh",
        bvh=tuple(str(p) for p in paths),
        units=units,
        effector=effector,
        up=up,
        facing=facing,
        fps=fps,
        mirror=mirror,
    )
    ds = load_dataset(src, cfg=cfg)
    return ds, ds.notes
