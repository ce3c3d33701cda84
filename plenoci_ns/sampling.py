"""Farthest point sampling, once for the package (evidence views of the diff, instance-clustering superpoints)."""

from __future__ import annotations

from typing import Union

import numpy as np
import torch


def farthest_point_sampling(points: Union[np.ndarray, torch.Tensor], k: int, start: int = 0) -> np.ndarray:
    """Indices of ``min(k, N)`` of the ``points [N, D]``, in the order picked: ``start`` first, then each time the
    point farthest (Euclidean) from all picked so far. Computed in the points' own float precision."""
    x = points.detach().cpu().numpy() if isinstance(points, torch.Tensor) else np.asarray(points)
    n = x.shape[0]
    k = min(int(k), n)
    idx = np.empty(k, dtype=np.int64)
    if k == 0:
        return idx
    idx[0] = start
    # Exact, but only the points a new centre can move are updated: squared distances (same argmax and minimum as
    # the distances), and a new centre c picked at distance r = sqrt(d_max) can only lower d_i for points closer to
    # c than d_i <= r, so a k-d tree's ball of radius r (slightly widened against rounding) holds all of them. The
    # plain O(N k) loop took 375 s for 16k centres among 200k points (the instance superpoints of a large model).
    from scipy.spatial import cKDTree  # deferred: slow import

    tree = cKDTree(x)

    def sqdist(rows, c):
        diff = x[rows] - c
        return np.add.reduce(diff * diff, axis=1)

    d = sqdist(slice(None), x[start])
    for j in range(1, k):
        i = int(np.argmax(d))
        idx[j] = i
        # the ball always holds i itself (distance 0)
        near = np.asarray(tree.query_ball_point(x[i], float(np.sqrt(d[i])) * (1 + 1e-6) + 1e-12), dtype=np.int64)
        d[near] = np.minimum(d[near], sqdist(near, x[i]))
    return idx
