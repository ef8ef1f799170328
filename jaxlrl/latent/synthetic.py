"""Small synthetic datasets for tests and benchmarks: noisy cycles embedded in D dims.

Shape legend: ``N`` frames, ``D`` channels, ``P`` sequences.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cycles_dataset"]


def cycles_dataset(
    n_patterns: int = 3,
    seqs_per_pattern: int = 2,
    frames: int = 20,
    d: int = 12,
    *,
    noise: float = 0.02,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sequences tracing ``n_patterns`` distinct closed loops, embedded into ``d`` channels.

    Each pattern is a circle in its own random 2-plane of a 3-D space around its own centre
    (so patterns are separated), mapped to ``d`` channels by a fixed random non-linear
    (tanh) embedding, plus Gaussian noise. Each sequence traverses one loop once with a
    random phase and slightly varied speed.

    Returns:
      ``(Y [N, D], seq_starts [P], labels [N])`` with ``N = n_patterns*seqs_per_pattern*frames``.
    """
    rng = np.random.default_rng(seed)
    emb = rng.normal(size=(3, d)) / np.sqrt(3)
    off = rng.normal(size=(d,)) * 0.1
    centres = 2.0 * rng.normal(size=(n_patterns, 3))
    ys, starts, labels = [], [], []
    t0 = 0
    for p in range(n_patterns):
        basis, _ = np.linalg.qr(rng.normal(size=(3, 2)))
        for _ in range(seqs_per_pattern):
            phase = rng.uniform(0, 2 * np.pi)
            speed = rng.uniform(0.9, 1.1)
            th = phase + speed * np.linspace(0, 2 * np.pi, frames, endpoint=False)
            z = centres[p] + np.stack([np.cos(th), np.sin(th)], axis=1) @ basis.T
            y = np.tanh(z @ emb + off) * 3.0 + noise * rng.normal(size=(frames, d))
            ys.append(y)
            starts.append(t0)
            labels.extend([p] * frames)
            t0 += frames
    return np.concatenate(ys, 0), np.asarray(starts, np.int64), np.asarray(labels, np.int64)
