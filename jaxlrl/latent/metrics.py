"""Continuity metrics of a latent embedding (host-side NumPy; the numbers behind the paper's
Figure 2/3 argument that GPDM latents are smoother than GPLVM ones).

Shape legend: ``N`` frames, ``D`` channels, ``Q`` latent dims, ``P`` sequences.

References:
  Venna & Kaski, "Neighborhood preservation in nonlinear projection methods: an
  experimental study", ICANN 2001 (trustworthiness and continuity, eqs. 1–2).
"""

from __future__ import annotations

import numpy as np

from jaxlrl.errors import JaxlrlError

__all__ = ["continuity_metrics", "trustworthiness", "jump_ratios"]


#: Rows of the distance matrix held at once: the metrics stream over ``[chunk, N]`` blocks
#: (``N × N`` distance, order and rank matrices were 3+ GB at N = 10⁴).
CHUNK_BYTES = 64 * 2**20


def _chunks(n: int, k: int = 1):
    rows = max(1, CHUNK_BYTES // (8 * n * max(1, k)))
    for s in range(0, n, rows):
        yield s, min(n, s + rows)


def _sqdist_rows(a: np.ndarray, sq: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Squared distances ``[hi − lo, N]`` from rows ``lo:hi`` of ``a`` (self = inf)."""
    d2 = np.maximum(sq[lo:hi, None] + sq[None, :] - 2.0 * a[lo:hi] @ a.T, 0.0)
    d2[np.arange(hi - lo), np.arange(lo, hi)] = np.inf
    return d2


def _knn(a: np.ndarray, k: int) -> np.ndarray:
    """``[N, k]`` the ``k`` nearest other points of every point, nearest first (ties by
    index: a stable sort of each row's distances)."""
    sq = np.sum(a * a, axis=1)
    out = np.empty((a.shape[0], k), np.int64)
    for lo, hi in _chunks(a.shape[0]):
        out[lo:hi] = np.argsort(_sqdist_rows(a, sq, lo, hi), axis=1, kind="stable")[:, :k]
    return out


def _ranks_of(a: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``[N, k]`` rank (1 = nearest) of point ``cols[i, j]`` among ``i``'s neighbours in
    ``a``: the position a stable sort of row ``i`` puts it at, ``#closer + #equally close
    with a smaller index + 1``."""
    n, k = cols.shape
    sq = np.sum(a * a, axis=1)
    idx = np.arange(n)
    out = np.empty((n, k), np.int64)
    for lo, hi in _chunks(n, k):
        d2 = _sqdist_rows(a, sq, lo, hi)
        c = cols[lo:hi]
        dij = np.take_along_axis(d2, c, axis=1)[:, :, None]
        closer = np.sum(d2[:, None, :] < dij, axis=2)
        ties = np.sum((d2[:, None, :] == dij) & (idx[None, None, :] < c[:, :, None]), axis=2)
        out[lo:hi] = closer + ties + 1
    return out


def _trust(high: np.ndarray, knn_low: np.ndarray, k: int) -> float:
    n = high.shape[0]
    r = _ranks_of(high, knn_low[:, :k])
    penalty = np.sum(np.maximum(r - k, 0))
    return float(1.0 - 2.0 / (n * k * (2 * n - 3 * k - 1)) * penalty)


def trustworthiness(high: np.ndarray, low: np.ndarray, k: int) -> float:
    """Trustworthiness of ``low`` w.r.t. ``high`` (swap the arguments for continuity).

    ``T(k) = 1 − 2 / (N k (2N − 3k − 1)) Σ_i Σ_{j ∈ U_k(i)} (r(i, j) − k)``, with ``U_k(i)``
    the ``k`` nearest neighbours of ``i`` in ``low`` that are not among its ``k`` nearest in
    ``high`` and ``r(i, j)`` the rank of ``j`` in ``high``. Streams over row blocks
    (``O(N k)`` memory besides one ``[chunk, N]`` block).
    """
    high = np.asarray(high, dtype=np.float64)
    low = np.asarray(low, dtype=np.float64)
    return _trust(high, _knn(low, k), k)


def jump_ratios(x: np.ndarray, seq_starts: np.ndarray) -> np.ndarray:
    """Per sequence: the largest consecutive latent step over the median step, ``[P]``."""
    n = x.shape[0]
    starts = np.asarray(seq_starts, dtype=np.int64)
    ends = np.append(starts[1:], n)
    out = []
    for s, e in zip(starts, ends):
        steps = np.linalg.norm(np.diff(x[s:e], axis=0), axis=1)
        med = np.median(steps)
        out.append(steps.max() / max(med, 1e-12))
    return np.asarray(out)


def continuity_metrics(Y, X, seq_starts, *, k: int = 10, Y_rec=None) -> dict:
    """Reconstruction and continuity numbers of an embedding.

    Args:
      Y: ``[N, D]`` data (data units).
      X: ``[N, Q]`` latents.
      seq_starts: ``[P]`` first frame of each sequence.
      k: neighbourhood size of trustworthiness / continuity.
      Y_rec: ``[N, D]`` the model's reconstruction of ``Y`` (its prediction at ``X``). If
        ``None``, the leave-one-out mean of the ``k`` nearest latent neighbours' frames is
        used instead (a model-free reconstruction).

    Returns:
      dict with ``rmse`` (root-mean-square reconstruction error over all entries, data
      units), ``max_jump_ratio`` (over sequences, the largest consecutive latent step
      relative to that sequence's median step), ``mean_jump_ratio`` (mean over sequences),
      ``trustworthiness`` and ``continuity`` (Venna & Kaski, in [0, 1], 1 is best), ``k``.

    Raises:
      JaxlrlError: shapes disagree, or ``k`` is out of range.
    """
    Y = np.asarray(Y, dtype=np.float64)
    X = np.asarray(X, dtype=np.float64)
    if Y.ndim != 2 or X.ndim != 2 or Y.shape[0] != X.shape[0]:
        raise JaxlrlError(
            f"Y [N, D] and X [N, Q] must have the same N; got {Y.shape} and {X.shape}", field="X"
        )
    n = Y.shape[0]
    if not (1 <= k < (n - 1) / 1.5):
        raise JaxlrlError(
            f"k must satisfy 1 <= k < (N-1)/1.5 = {(n - 1) / 1.5:.1f}, got {k}", field="k"
        )
    knn_y, knn_x = _knn(Y, k), _knn(X, k)  # each found once for all three uses
    if Y_rec is None:
        Y_rec = Y[knn_x].mean(axis=1)
    Y_rec = np.asarray(Y_rec, dtype=np.float64)
    if Y_rec.shape != Y.shape:
        raise JaxlrlError(f"Y_rec must have shape {Y.shape}, got {Y_rec.shape}", field="Y_rec")
    ratios = jump_ratios(X, seq_starts)
    return {
        "rmse": float(np.sqrt(np.mean((Y - Y_rec) ** 2))),
        "max_jump_ratio": float(ratios.max()),
        "mean_jump_ratio": float(ratios.mean()),
        "trustworthiness": _trust(Y, knn_x, k),
        "continuity": _trust(X, knn_y, k),
        "k": int(k),
    }
