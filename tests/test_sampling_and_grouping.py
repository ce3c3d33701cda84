"""The fast paths of the instance clustering against their plain definitions (same outputs, exactly)."""

import numpy as np
import pytest

from plenoci_ns.sampling import farthest_point_sampling
from plenoci_ns.splat.instance import _absorb_small_groups


def _fps_plain(x, k, start):
    idx = np.empty(k, dtype=np.int64)
    idx[0] = start
    d = np.linalg.norm(x - x[start], axis=1)
    for j in range(1, k):
        idx[j] = int(np.argmax(d))
        d = np.minimum(d, np.linalg.norm(x - x[idx[j]], axis=1))
    return idx


@pytest.mark.parametrize("n,dim,k,seed", [(4000, 3, 400, 0), (3000, 11, 600, 1), (500, 2, 500, 2), (2000, 5, 64, 3)])
def test_farthest_point_sampling_equals_the_plain_loop(n, dim, k, seed):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, dim)) * rng.uniform(0.1, 3.0, size=dim)
    x[: n // 10] = x[0]  # duplicates: zero distances and ties
    start = int(rng.integers(n))
    got = farthest_point_sampling(x, k, start)
    assert np.array_equal(got, _fps_plain(x, min(k, n), start))
    assert len(set(got[: min(k, len(np.unique(x, axis=0)))].tolist())) == min(k, len(np.unique(x, axis=0)))


def _absorb_plain(roots, label, f_core, pairs, min_size):
    """The loop `cluster_instances` step 4 ran before it was vectorised."""
    roots = roots.copy()
    g_ids, g_inv = np.unique(roots[label], return_inverse=True)
    g_cnt = np.bincount(g_inv)
    small = g_ids[g_cnt < min_size]
    if small.size == 0 or g_ids.size == 1:
        return roots, False
    g_mean = np.zeros((g_ids.size, f_core.shape[1]))
    np.add.at(g_mean, g_inv, f_core)
    g_mean /= g_cnt[:, None]
    pos_of = {g: i for i, g in enumerate(g_ids)}
    changed = False
    rp = roots[pairs] if pairs.size else np.zeros((0, 2), int)
    for g in small:
        best, best_d = None, np.inf
        for ri, rj in rp.tolist():
            other = rj if ri == g else ri if rj == g else None
            if other is None or other == g:
                continue
            d = np.linalg.norm(g_mean[pos_of[g]] - g_mean[pos_of[other]])
            if d < best_d:
                best, best_d = other, d
        if best is not None:
            roots[roots == g] = best
            changed = True
    return roots, changed


@pytest.mark.parametrize("seed", range(6))
def test_small_group_absorption_equals_the_plain_loop(seed):
    rng = np.random.default_rng(seed)
    K, N = 60, 900
    label = np.sort(rng.integers(0, K, N))
    label = np.unique(label, return_inverse=True)[1]
    K = int(label.max()) + 1
    roots = rng.integers(0, K, K)
    roots = roots[roots]  # some superpoints already share a root
    f = rng.normal(size=(N, 4))
    pairs = np.unique(np.sort(rng.integers(0, K, (150, 2)), axis=1), axis=0)
    a, ca = _absorb_small_groups(roots, label, f, pairs, 25)
    b, cb = _absorb_plain(roots, label, f, pairs, 25)
    assert ca == cb
    assert np.array_equal(a[label], b[label])
