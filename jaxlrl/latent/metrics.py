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


def _sqdist(a: np.ndarray) -> np.ndarray:
    sq = np.sum(a * a, axis=1)
    d2 = np.maximum(sq[:, None] + sq[None, :] - 2.0 * a @ a.T, 0.0)
    np.fill_diagonal(d2, np.inf)
    return d2


def _order(a: np.ndarray) -> np.ndarray:
    """``order[i]`` = the other points sorted by distance from ``i`` (self last)."""
    return np.argsort(_sqdist(a), axis=1, kind="stable")


def _ranks(order: np.ndarray) -> np.ndarray:
    """``ranks[i, j]`` = rank of j among i's neighbours (1 = nearest; self gets N)."""
    n = order.shape[0]
    ranks = np.empty((n, n), dtype=np.int64)
    ranks[np.arange(n)[:, None], order] = np.arange(1, n + 1)[None, :]
    return ranks


def _trust(order_high: np.ndarray, order_low: np.ndarray, k: int) -> float:
    n = order_high.shape[0]
    r = np.take_along_axis(_ranks(order_high), order_low[:, :k], axis=1)
    penalty = np.sum(np.maximum(r - k, 0))
    return float(1.0 - 2.0 / (n * k * (2 * n - 3 * k - 1)) * penalty)


def trustworthiness(high: np.ndarray, low: np.ndarray, k: int) -> float:
    """Trustworthiness of ``low`` w.r.t. ``high`` (swap the arguments for continuity).

    ``T(k) = 1 − 2 / (N k (2N − 3k − 1)) Σ_i Σ_{j ∈ U_k(i)} (r(i, j) − k)``, with ``U_k(i)``
    the ``k`` nearest neighbours of ``i`` in ``low`` that are not among its ``k`` nearest in
    ``high`` and ``r(i, j)`` the rank of ``j`` in ``high``.
    """
    return _trust(_order(high), _order(low), k)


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
    order_y, order_x = _order(Y), _order(X)  # each sorted once for all three uses
    if Y_rec is None:
        Y_rec = Y[order_x[:, :k]].mean(axis=1)
    Y_rec = np.asarray(Y_rec, dtype=np.float64)
    if Y_rec.shape != Y.shape:
        raise JaxlrlError(f"Y_rec must have shape {Y.shape}, got {Y_rec.shape}", field="Y_rec")
    ratios = jump_ratios(X, seq_starts)
    return {
        "rmse": float(np.sqrt(np.mean((Y - Y_rec) ** 2))),
        "max_jump_ratio": float(ratios.max()),
        "mean_jump_ratio": float(ratios.mean()),
        "trustworthiness": _trust(order_y, order_x, k),
        "continuity": _trust(order_x, order_y, k),
        "k": int(k),
    }
