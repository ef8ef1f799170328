"""The :class:`Dataset` value: pose sequences in the body frame plus what is needed to use them."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from jaxlrl.errors import JaxlrlError
from jaxlrl.motion.root import BodyFrame, from_body_frame
from jaxlrl.motion.skeleton import Skeleton, skeleton_from_dict, skeleton_to_dict

#: Floor of the per-channel standard deviation (constant channels standardise to 0).
STD_FLOOR = 1e-6


@dataclasses.dataclass(frozen=True, eq=False)
class Dataset:
    """Motion data for the latent models.

    Attributes:
      Y: [N, D] float64 poses, body frame, AMC units (degrees).
      seq_starts: [P] int64 start row of each sequence (contiguous, last ends at N).
      skeleton: the skeleton the channels belong to.
      channel_names: D names (``skeleton.channel_names``).
      fps: frame rate.
      labels: per sequence ``{"pattern", "hand", "mirrored", "source"}``.
      mean: [D] per-channel mean of Y.
      std: [D] per-channel std of Y, floored at :data:`STD_FLOOR`.
      guard_frame: row of a guard pose (default RL start state).
      heading: [P] heading (radians about +y) removed from each sequence.
      origin: [P, 3] ground translation removed from each sequence.
      source_fps: the capture's own frame rate before resampling to ``fps`` (exports are
        written at it); ``None``: ``fps`` (the data were never resampled).
      notes: what the loader declared, inferred or detected (unit, effector, axes, frame
        count warnings), one line each; not stored with a checkpoint.
    """

    Y: np.ndarray
    seq_starts: np.ndarray
    skeleton: Skeleton
    channel_names: tuple[str, ...]
    fps: float
    labels: tuple[dict, ...]
    mean: np.ndarray
    std: np.ndarray
    guard_frame: int
    heading: np.ndarray | None = None
    origin: np.ndarray | None = None
    source_fps: float | None = None
    notes: tuple[str, ...] = ()

    @property
    def capture_fps(self) -> float:
        """The capture's own frame rate (:attr:`source_fps`, else :attr:`fps`)."""
        return float(self.fps if self.source_fps is None else self.source_fps)

    # ---- construction -------------------------------------------------------------------
    @classmethod
    def from_sequences(
        cls,
        skeleton: Skeleton,
        seqs: Sequence[np.ndarray],
        *,
        fps: float,
        labels: Sequence[dict],
        frames: Sequence | None = None,
        guard_frame: int | None = None,
        source_fps: float | None = None,
    ) -> Dataset:
        """Stack sequences ``[T_p, D]`` into a dataset; computes mean/std and a guard frame.

        ``frames``: optional per-sequence :class:`jaxlrl.motion.root.BodyFrame`. The guard frame
        defaults to the first frame of the sequence whose first frame is nearest (in
        standardised units) to the mean first frame.
        """
        D = skeleton.n_channels
        seqs = [np.asarray(s, dtype=np.float64) for s in seqs]
        if not seqs:
            raise JaxlrlError("expected at least one sequence", field="seqs")
        for k, s in enumerate(seqs):
            if s.ndim != 2 or s.shape[1] != D or len(s) < 1:
                raise JaxlrlError(
                    f"sequence {k}: expected shape [T, {D}], got {s.shape}", field="seqs"
                )
        if len(labels) != len(seqs):
            raise JaxlrlError(f"expected {len(seqs)} labels, got {len(labels)}", field="labels")
        Y = np.concatenate(seqs, axis=0)
        if not np.all(np.isfinite(Y)):
            raise JaxlrlError("poses contain NaN or inf", field="Y")
        starts = np.cumsum([0] + [len(s) for s in seqs[:-1]]).astype(np.int64)
        mean = Y.mean(axis=0)
        std = np.maximum(Y.std(axis=0), STD_FLOOR)
        if guard_frame is None:
            firsts = (Y[starts] - mean) / std
            k = int(np.argmin(np.sum((firsts - firsts.mean(0)) ** 2, axis=1)))
            guard_frame = int(starts[k])
        heading = origin = None
        if frames is not None:
            heading = np.asarray([f.heading for f in frames], dtype=np.float64)
            origin = np.asarray([f.origin for f in frames], dtype=np.float64).reshape(len(seqs), 3)
        return cls(
            Y=Y,
            seq_starts=starts,
            skeleton=skeleton,
            channel_names=skeleton.channel_names,
            fps=float(fps),
            labels=tuple(dict(l) for l in labels),
            mean=mean,
            std=std,
            guard_frame=int(guard_frame),
            heading=heading,
            origin=origin,
            source_fps=None if source_fps is None else float(source_fps),
        )

    # ---- views --------------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        return int(self.Y.shape[0])

    @property
    def n_sequences(self) -> int:
        return int(len(self.seq_starts))

    @property
    def seq_lengths(self) -> np.ndarray:
        """[P] frames per sequence."""
        return np.diff(np.append(self.seq_starts, self.n_frames)).astype(np.int64)

    def sequences(self) -> list[np.ndarray]:
        """List of [T_p, D] arrays."""
        ends = np.append(self.seq_starts[1:], self.n_frames)
        return [self.Y[s:e] for s, e in zip(self.seq_starts, ends)]

    def seq_ids(self) -> np.ndarray:
        """[N] sequence index of every row."""
        return np.repeat(np.arange(self.n_sequences), self.seq_lengths)

    def standardise(self, Y) -> np.ndarray:
        """(Y − mean) / std, any leading shape."""
        return (np.asarray(Y) - self.mean) / self.std

    def unstandardise(self, Z) -> np.ndarray:
        """Z · std + mean."""
        return np.asarray(Z) * self.std + self.mean

    def subset(self, seq_indices) -> Dataset:
        """Dataset of the chosen sequences (stats recomputed; guard frame re-chosen)."""
        idx = [int(i) for i in np.atleast_1d(seq_indices)]
        if not idx or any(i < 0 or i >= self.n_sequences for i in idx):
            raise JaxlrlError(
                f"expected sequence indices in [0, {self.n_sequences})", field="seq_indices"
            )
        seqs = self.sequences()
        frames = None
        if self.heading is not None:
            frames = [BodyFrame(float(self.heading[i]), self.origin[i]) for i in idx]
        return Dataset.from_sequences(
            self.skeleton,
            [seqs[i] for i in idx],
            fps=self.fps,
            labels=[self.labels[i] for i in idx],
            frames=frames,
            source_fps=self.source_fps,
        )

    def world_sequence(self, p: int) -> np.ndarray:
        """Sequence ``p`` restored to world coordinates (undoing the body frame)."""
        seq = self.sequences()[p]
        if self.heading is None:
            return seq.copy()
        return from_body_frame(
            self.skeleton, seq, BodyFrame(float(self.heading[p]), self.origin[p])
        )

    # ---- serialisation ------------------------------------------------------------------
    def meta_dict(self) -> dict:
        """JSON-serialisable dict of everything but the big arrays."""
        return {
            "labels": [dict(l) for l in self.labels],
            "fps": float(self.fps),
            "channel_names": list(self.channel_names),
            "guard_frame": int(self.guard_frame),
            "skeleton": skeleton_to_dict(self.skeleton),
            "seq_starts": [int(s) for s in self.seq_starts],
            "heading": None if self.heading is None else [float(h) for h in self.heading],
            "origin": None if self.origin is None else [[float(v) for v in o] for o in self.origin],
            "source_fps": None if self.source_fps is None else float(self.source_fps),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays (``Y``, ``seq_starts``, ``mean``, ``std``) for a checkpoint."""
        return {"Y": self.Y, "seq_starts": self.seq_starts, "mean": self.mean, "std": self.std}

    @classmethod
    def from_parts(cls, arrays: dict, meta: dict) -> Dataset:
        """Inverse of (:meth:`arrays`, :meth:`meta_dict`).

        Raises:
          JaxlrlError: a missing key (named as ``dataset.<key>``) or a value of the wrong
            type in ``arrays`` / ``meta``.
        """
        try:
            return cls._from_parts(arrays, meta)
        except KeyError as err:
            raise JaxlrlError(
                f"the dataset description has no {err.args[0]!r}", field=f"dataset.{err.args[0]}"
            ) from None
        except (TypeError, ValueError) as err:
            raise JaxlrlError(f"unreadable dataset description: {err}", field="dataset") from None

    @classmethod
    def _from_parts(cls, arrays: dict, meta: dict) -> Dataset:
        sk = skeleton_from_dict(meta["skeleton"])
        return cls(
            Y=np.asarray(arrays["Y"], dtype=np.float64),
            seq_starts=np.asarray(arrays["seq_starts"], np.int64),
            skeleton=sk,
            channel_names=tuple(meta["channel_names"]),
            fps=float(meta["fps"]),
            labels=tuple(dict(l) for l in meta["labels"]),
            mean=np.asarray(arrays["mean"], np.float64),
            std=np.asarray(arrays["std"], np.float64),
            guard_frame=int(meta["guard_frame"]),
            heading=None
            if meta.get("heading") is None
            else np.asarray(meta["heading"], np.float64),
            origin=None if meta.get("origin") is None else np.asarray(meta["origin"], np.float64),
            # absent in checkpoints written before exports kept the capture's rate
            source_fps=None if meta.get("source_fps") is None else float(meta["source_fps"]),
        )
