"""k-means (k-means++ seeding, Lloyd iterations) and X-means (Pelleg & Moore 2000, BIC splits),
seeded through ``numpy.random.Generator``: the clustering Cluster-RTSP runs in C-space."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_KMEANS_N_INIT = 10
_KMEANS_MAX_ITER = 300


def _sq_dists(x: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances between rows of ``x`` and ``centers``."""
    return np.sum((x[:, None, :] - centers[None, :, :]) ** 2, axis=-1)


def _lloyd(
    x: np.ndarray, centers: np.ndarray, max_iter: int = _KMEANS_MAX_ITER
) -> tuple[np.ndarray, np.ndarray, float]:
    """Lloyd iterations from ``centers``; an emptied cluster is reseeded at the worst-fit point."""
    centers = centers.copy()
    k = centers.shape[0]
    labels = np.full(x.shape[0], -1)
    for _ in range(max_iter):
        d2 = _sq_dists(x, centers)
        new_labels = np.argmin(d2, axis=1)
        counts = np.bincount(new_labels, minlength=k)
        for empty in np.flatnonzero(counts == 0):
            fit = d2[np.arange(x.shape[0]), new_labels]
            fit[counts[new_labels] < 2] = -1.0  # never empty another cluster
            worst = int(np.argmax(fit))
            counts[new_labels[worst]] -= 1
            new_labels[worst] = empty
            counts[empty] = 1
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        one_hot = labels[:, None] == np.arange(k)[None, :]
        centers = (one_hot.T @ x) / counts[:, None]
    sse = float(np.sum((x - centers[labels]) ** 2))
    return centers, labels, sse


def _kmeans_pp(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding; ``x`` must hold at least ``k`` distinct rows."""
    n = x.shape[0]
    idx = [int(rng.integers(n))]
    d2 = np.sum((x - x[idx[0]]) ** 2, axis=1)
    for _ in range(1, k):
        cum = np.cumsum(d2)
        nxt = min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), n - 1)
        while d2[nxt] <= 0:  # guard against landing on a chosen point through rounding
            nxt = (nxt + 1) % n
        idx.append(nxt)
        np.minimum(d2, np.sum((x - x[nxt]) ** 2, axis=1), out=d2)
    return x[idx].copy()


def kmeans(
    x: np.ndarray, k: int, rng: np.random.Generator, n_init: int = _KMEANS_N_INIT
) -> tuple[np.ndarray, np.ndarray, float]:
    """Best of ``n_init`` k-means++ / Lloyd runs on distinct rows ``x``: centers, labels, SSE."""
    best: tuple[np.ndarray, np.ndarray, float] | None = None
    for _ in range(n_init):
        run = _lloyd(x, _kmeans_pp(x, k, rng))
        if best is None or run[2] < best[2]:
            best = run
    assert best is not None
    return best


def _spherical_bic(x: np.ndarray, labels: np.ndarray, centers: np.ndarray) -> float:
    """Standard BIC of a hard-assigned mixture of spherical Gaussians with one shared variance.

    Pelleg & Moore (2000) with the per-dimension variance ``sigma^2 = SSE / (d (R - K))``:
    ``log L = sum_k R_k log(R_k / R) - (R d / 2) log(2 pi sigma^2) - d (R - K) / 2`` and
    ``p = (K - 1) + K d + 1`` free parameters; ``BIC = log L - (p / 2) log R`` (higher is better).
    Returns -inf when there are too few points to estimate the variance.
    """
    r, d = x.shape
    k = centers.shape[0]
    if r <= k:
        return -math.inf
    sse = float(np.sum((x - centers[labels]) ** 2))
    var = max(sse / (d * (r - k)), np.finfo(np.float64).tiny)
    sizes = np.bincount(labels, minlength=k).astype(np.float64)
    sizes = sizes[sizes > 0]
    log_l = float(np.sum(sizes * np.log(sizes / r))) - 0.5 * r * d * math.log(2 * math.pi * var)
    log_l -= 0.5 * d * (r - k)
    n_params = (k - 1) + k * d + 1
    return log_l - 0.5 * n_params * math.log(r)


def _try_split(points: np.ndarray, center: np.ndarray) -> np.ndarray | None:
    """Cluster-RTSP's split: children at ``center +- (dist/3) u`` towards the farthest point.

    Points go to the nearer child and the child means are recomputed once. Returns the two child
    centres if the split beats the parent on BIC, else None.
    """
    offsets = points - center
    dist = np.sqrt(np.sum(offsets**2, axis=1))
    far = int(np.argmax(dist))
    if dist[far] <= 0:
        return None
    step = offsets[far] / dist[far] * (dist[far] / 3.0)
    children = np.vstack([center + step, center - step])
    labels = np.argmin(_sq_dists(points, children), axis=1)
    counts = np.bincount(labels, minlength=2)
    if (counts == 0).any():
        return None
    children = np.vstack([points[labels == c].mean(axis=0) for c in range(2)])
    parent_bic = _spherical_bic(points, np.zeros(points.shape[0], dtype=np.intp), center[None, :])
    if _spherical_bic(points, labels, children) > parent_bic:
        return children
    return None


@dataclass
class XMeansResult:
    """X-means output: raw-space centroids, label per input row, and cluster sizes (all rows)."""

    centers: np.ndarray
    labels: np.ndarray
    sizes: np.ndarray

    @property
    def k(self) -> int:
        """Number of clusters found."""
        return int(self.centers.shape[0])


def xmeans(
    x: np.ndarray,
    kmin: int,
    kmax: int,
    weights: np.ndarray,
    rng: np.random.Generator,
) -> XMeansResult:
    """X-means as in Cluster-RTSP, with a standard spherical-Gaussian BIC (:func:`_spherical_bic`).

    Rows are deduplicated first (duplicates make a split divide by zero). Starting from k-means with
    ``min(kmin, kmax, #distinct)`` clusters (10 k-means++ inits), each pass tries to split every
    cluster of more than one point (:func:`_try_split`), accepting while fewer than ``kmax``
    clusters exist; after a pass with splits the centres are refined by Lloyd iterations over all
    points (Pelleg & Moore's Improve-Params; the spec is silent here). Passes stop when none splits
    or ``kmax`` is reached. Finally k-means with the found k is re-run on ``weights * x``.

    The returned centroids are in the raw (unweighted) space -- the mean of each final cluster --
    so that Cluster-RTSP's score ``||w * (mu_c - q)||`` compares like with like. Sizes count every
    input row, duplicates included.
    """
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"x must be a non-empty (n, d) array, got shape {x.shape}")
    if w.shape != (x.shape[1],) or not (np.isfinite(w).all() and (w > 0).all()):
        raise ValueError(f"weights must be a positive finite ({x.shape[1]},) array")
    if kmin < 1 or kmax < 1:
        raise ValueError(f"kmin and kmax must be >= 1, got kmin={kmin}, kmax={kmax}")
    # Fix: the original hands k-means fewer points than kmin, and splits clusters of duplicates.
    uniq, inverse = np.unique(x, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    k0 = max(1, min(kmin, kmax, uniq.shape[0]))
    centers, labels, _ = kmeans(uniq, k0, rng)
    while centers.shape[0] < kmax:
        new_centers: list[np.ndarray] = []
        n_clusters = centers.shape[0]
        split_any = False
        for c in range(centers.shape[0]):
            members = uniq[labels == c]
            children = None
            if members.shape[0] > 1 and n_clusters < kmax:
                children = _try_split(members, centers[c])
            if children is None:
                new_centers.append(centers[c][None, :])
            else:
                new_centers.append(children)
                n_clusters += 1
                split_any = True
        if not split_any:
            break
        centers, labels, _ = _lloyd(uniq, np.vstack(new_centers))
    k = centers.shape[0]
    _, labels, _ = kmeans(uniq * w, k, rng)
    raw_centers = np.vstack([uniq[labels == c].mean(axis=0) for c in range(k)])
    all_labels = labels[inverse]
    return XMeansResult(
        centers=raw_centers, labels=all_labels, sizes=np.bincount(all_labels, minlength=k)
    )
