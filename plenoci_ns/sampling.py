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
    d = np.linalg.norm(x - x[start], axis=1)
    for j in range(1, k):
        idx[j] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(x - x[idx[j]], axis=1))
    return idx
