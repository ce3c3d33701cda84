"""Instance features in the spirit of InstanceGaussian: the contrastive loss, the clustering into instance ids,
and the colourings the viewer shows.

Every Gaussian carries a feature vector ``f_i`` (``instance_features``, dimension configurable). Rendered features
``F(p) = sum_i f_i alpha_i T_i`` are pulled, per training image, towards the mean feature of the pixel's instance
mask (cohesion) while the masks' means are pushed at least a margin apart (separation). Mask ids need not agree
between images: the loss only compares pixels of one image.

After training the Gaussians are clustered into instance ids (:func:`cluster_instances`): spatial superpoints
(farthest-point centres, joined by joint feature/position distance) give an over-segmentation, and adjacent
superpoints are merged bottom-up by centroid linkage of their mean features (see `InstanceClusteringConfig`).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, field
from typing import Dict, Literal, Optional, Tuple, Type

import numpy as np
import torch
from torch import Tensor

from plenoci_ns.sampling import farthest_point_sampling


# ------------------------------------------------------------------------------------------- contrastive loss
def contrastive_instance_loss(
    features: Tensor,
    masks: Tensor,
    *,
    num_pixels: int = 4096,
    margin: float = 1.0,
    separation_weight: float = 1.0,
    min_pixels: int = 16,
    generator: Optional[torch.Generator] = None,
) -> Tuple[Tensor, Dict[str, float]]:
    """Cohesion + separation loss of rendered features against one image's instance masks.

    Args:
        features: [H, W, F] rendered features.
        masks: [H, W] int64 instance ids of this image (-1 or below: unlabelled, ignored).
        num_pixels: pixels sampled per image (all labelled pixels if fewer).
        margin: minimum distance between two masks' mean features (separation is zero beyond it).
        separation_weight: weight of the separation term.
        min_pixels: masks with fewer sampled pixels are ignored (their mean is too noisy).
        generator: torch generator for the pixel sample (determinism).

    Returns:
        (loss, stats) with stats ``cohesion``, ``separation`` (floats) and ``num_masks``.
        The loss is zero (with a graph) when fewer than one usable mask is present.
    """
    H, W, Fdim = features.shape
    if masks.shape != (H, W):
        raise ValueError(f"instance masks are {tuple(masks.shape)}, rendered features {H}x{W}: sizes must agree")
    f = features.reshape(-1, Fdim)
    m = masks.reshape(-1).to(f.device)
    labelled = torch.nonzero(m >= 0, as_tuple=True)[0]
    if labelled.numel() == 0:
        return f.sum() * 0.0, {"cohesion": 0.0, "separation": 0.0, "num_masks": 0}
    if labelled.numel() > num_pixels:
        perm = torch.randperm(labelled.numel(), generator=generator, device="cpu")[:num_pixels].to(labelled.device)
        labelled = labelled[perm]
    fs = f[labelled]
    ms = m[labelled]
    uniq, inv, counts = torch.unique(ms, return_inverse=True, return_counts=True)
    keep = counts >= min_pixels
    if int(keep.sum()) == 0:
        return f.sum() * 0.0, {"cohesion": 0.0, "separation": 0.0, "num_masks": 0}
    K = uniq.numel()
    sums = torch.zeros(K, Fdim, dtype=fs.dtype, device=fs.device).index_add_(0, inv, fs)
    means = sums / counts[:, None].to(fs.dtype)
    pix_keep = keep[inv]
    cohesion = ((fs[pix_keep] - means[inv[pix_keep]]) ** 2).sum(-1).mean()
    mk = means[keep]
    if mk.shape[0] >= 2:
        d = torch.cdist(mk, mk)
        iu = torch.triu_indices(mk.shape[0], mk.shape[0], offset=1, device=mk.device)
        separation = torch.relu(margin - d[iu[0], iu[1]]).pow(2).mean()
    else:
        separation = mk.sum() * 0.0
    loss = cohesion + separation_weight * separation
    return loss, {"cohesion": float(cohesion.detach()), "separation": float(separation.detach()),
                  "num_masks": int(keep.sum())}


# ------------------------------------------------------------------------------------------- clustering
@dataclass
class InstanceClusteringConfig:
    """How Gaussians are grouped into instance ids after training (features and position).

    Bottom-up, as InstanceGaussian's instance aggregation: spatial superpoints (farthest-point centres, each
    Gaussian joins the candidate centre nearest in the joint feature/position space), then adjacent superpoints are
    merged closest-first by the distance of their *group* mean features (centroid linkage: a group's mean is
    recomputed after every merge). Ours, not InstanceGaussian's: the number of superpoints follows the number of
    Gaussians, and merging uses centroid rather than single linkage, because single linkage chained objects into
    the background through boundary Gaussians with intermediate features (one id held 93-98 % of the Gaussians of
    GPU-trained rooms, issue 10).
    """

    _target: Type = field(default_factory=lambda: InstanceClusterer)
    points_per_superpoint: int = 40
    """About this many Gaussians per superpoint (the over-segmentation follows the model's size)."""
    min_superpoints: int = 32
    """At least this many superpoints (small models)."""
    max_superpoints: int = 2048
    """At most this many superpoints (large models)."""
    superpoint_space: Literal["joint", "position"] = "joint"
    """Where the farthest-point centres are drawn: 'joint' (features and position: a small object with its own
    feature gets its own centres however few Gaussians it has) or 'position' (space only)."""
    candidates: int = 4
    """'position' superpoints: each Gaussian joins the superpoint nearest in the joint space among its this many
    spatially nearest centres ('joint': the nearest centre in the joint space)."""
    position_weight: float = 0.5
    """Weight of position (in units of the scene's extent) against feature distance in the joint space."""
    merge_feature_distance: float = 0.5
    """Adjacent groups whose mean features are closer than this are merged (the loss's margin is 1.0)."""
    knn: int = 8
    """Neighbours per Gaussian in the spatial adjacency graph."""
    min_adjacent_pairs: int = 3
    """Two superpoints are adjacent when at least this many k-NN pairs connect them."""
    min_cluster_size: int = 10
    """Groups with fewer Gaussians are merged into the adjacent group with the closest mean feature."""
    min_opacity: float = 0.05
    """Gaussians below this opacity do not seed or shape clusters; they take the id of the nearest cluster."""
    max_points: int = 200_000
    """At most this many Gaussians (a deterministic subsample) build the clusters; the rest are assigned."""
    seed: int = 0
    """Seed of the subsample and the first farthest-point centre."""

    def num_superpoints(self, n: int) -> int:
        return int(min(max(n // max(self.points_per_superpoint, 1), self.min_superpoints), self.max_superpoints, n))

    def setup(self, **kwargs) -> "InstanceClusterer":
        return self._target(self, **kwargs)


class InstanceClusterer:
    """Groups Gaussians into instances (see `InstanceClusteringConfig`)."""

    def __init__(self, config: InstanceClusteringConfig):
        self.config = config

    @torch.no_grad()
    def __call__(self, means: Tensor, features: Tensor, opacities: Tensor) -> Tensor:
        """[N] int64 instance ids (0..M-1, numbered by decreasing size) for Gaussians with
        ``means`` [N,3], ``features`` [N,F] and ``opacities`` [N] in (0,1)."""
        return cluster_instances(means, features, opacities, self.config)


def _farthest_point_sample(x: np.ndarray, k: int, first: int) -> np.ndarray:
    return farthest_point_sampling(x, k, first)  # the package's one implementation (plenoci_ns.sampling)


def _centroid_linkage(fsum: np.ndarray, size: np.ndarray, edges: np.ndarray, max_dist: float) -> np.ndarray:
    """Agglomerate nodes along ``edges`` [E,2], closest group means first, while the distance of the two groups'
    mean features is below ``max_dist``; after a merge the group's mean is the size-weighted mean of its members.
    Returns each node's group root."""
    K = size.shape[0]
    fsum, size = fsum.copy(), size.astype(np.float64).copy()
    parent = np.arange(K)
    version = np.zeros(K, dtype=np.int64)
    nbrs = [set() for _ in range(K)]
    for i, j in edges.tolist():
        if i != j:
            nbrs[i].add(j)
            nbrs[j].add(i)

    def dist(i, j):
        return float(np.linalg.norm(fsum[i] / size[i] - fsum[j] / size[j]))

    heap = []
    for i in range(K):
        for j in nbrs[i]:
            if i < j:
                heap.append((dist(i, j), i, j, 0, 0))
    heapq.heapify(heap)
    while heap:
        d, i, j, vi, vj = heapq.heappop(heap)
        if d >= max_dist:
            break
        if parent[i] != i or parent[j] != j or version[i] != vi or version[j] != vj:
            continue  # stale: one side was merged or changed since this pair was pushed
        a, b = (i, j) if i < j else (j, i)  # keep the smaller index as the root (deterministic)
        parent[b] = a
        fsum[a] += fsum[b]
        size[a] += size[b]
        version[a] += 1
        nbrs[a] |= nbrs[b]
        nbrs[a].discard(a)
        nbrs[a].discard(b)
        for c in nbrs[b]:
            if c != a:
                nbrs[c].discard(b)
                nbrs[c].add(a)
        nbrs[b] = set()
        for c in nbrs[a]:
            heapq.heappush(heap, (dist(a, c), min(a, c), max(a, c), version[min(a, c)], version[max(a, c)]))
    roots = np.arange(K)
    for i in range(K):
        r = i
        while parent[r] != r:
            r = parent[r]
        roots[i] = r
    return roots


def cluster_instances(means: Tensor, features: Tensor, opacities: Tensor,
                      config: Optional[InstanceClusteringConfig] = None) -> Tensor:
    """Cluster Gaussians into instance ids (see `InstanceClusteringConfig`). Deterministic for fixed inputs/seed."""
    from scipy.spatial import cKDTree  # deferred: scipy.spatial is slow to import (change.* imports this module)

    cfg = config or InstanceClusteringConfig()
    N = means.shape[0]
    if N == 0:
        return torch.zeros(0, dtype=torch.int64)
    pos = means.detach().double().cpu().numpy()
    feat = features.detach().double().cpu().numpy()
    opa = opacities.detach().reshape(-1).double().cpu().numpy()
    rng = np.random.default_rng(cfg.seed)

    core = np.nonzero(opa >= cfg.min_opacity)[0]
    if core.size < 2:
        core = np.arange(N)
    if core.size > cfg.max_points:
        core = np.sort(rng.choice(core, size=cfg.max_points, replace=False))
    p_core, f_core = pos[core], feat[core]
    lo, hi = np.percentile(p_core, 2, axis=0), np.percentile(p_core, 98, axis=0)
    extent = float(np.max(hi - lo)) or 1.0
    pn = cfg.position_weight * p_core / extent
    joint = np.concatenate([f_core, pn], axis=1)

    # 1. superpoints: farthest-point centres (joint space or position); each Gaussian joins the centre nearest in
    #    the joint (feature, position) space (for 'position': among its `candidates` spatially nearest centres)
    K = cfg.num_superpoints(core.size)
    first = int(rng.integers(core.size))
    if cfg.superpoint_space == "joint":
        centres = _farthest_point_sample(joint, K, first=first)
        _, label = cKDTree(joint[centres]).query(joint, k=1)
        label = np.asarray(label).reshape(-1)
    else:
        centres = _farthest_point_sample(pn, K, first=first)
        nc = min(max(cfg.candidates, 1), centres.size)
        _, cand = cKDTree(pn[centres]).query(pn, k=nc)
        cand = np.asarray(cand).reshape(core.size, nc)
        d_joint = np.linalg.norm(joint[:, None, :] - joint[centres][cand], axis=2)
        label = cand[np.arange(core.size), d_joint.argmin(axis=1)]
    used, label = np.unique(label, return_inverse=True)  # drop centres nobody joined
    K = used.size

    # 2. superpoint statistics and spatial adjacency (k-NN pairs across superpoints)
    counts = np.bincount(label, minlength=K).astype(np.float64)
    fsum = np.zeros((K, feat.shape[1]))
    np.add.at(fsum, label, f_core)
    k = min(cfg.knn + 1, core.size)
    _, nbr = cKDTree(p_core).query(p_core, k=k)
    nbr = np.asarray(nbr).reshape(core.size, -1)
    a = np.repeat(label, nbr.shape[1])
    b = label[nbr.reshape(-1)]
    cross = a != b
    if cross.any():
        pairs, npairs = np.unique(np.stack([np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])], 1),
                                  axis=0, return_counts=True)
    else:
        pairs, npairs = np.zeros((0, 2), int), np.zeros(0, int)
    adjacent = pairs[npairs >= cfg.min_adjacent_pairs]

    # 3. bottom-up aggregation: centroid linkage over adjacent superpoints
    roots = _centroid_linkage(fsum, counts, adjacent, cfg.merge_feature_distance)

    # 4. small groups join their adjacent group of closest mean feature (any k-NN contact counts here)
    for _ in range(4):
        g_ids, g_inv = np.unique(roots[label], return_inverse=True)
        g_cnt = np.bincount(g_inv)
        small = g_ids[g_cnt < cfg.min_cluster_size]
        if small.size == 0 or g_ids.size == 1:
            break
        g_mean = np.zeros((g_ids.size, feat.shape[1]))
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
        if not changed:
            break

    core_group = roots[label]
    # 5. number groups by decreasing size (ties: smallest root), assign every Gaussian to its nearest core point
    g_ids, g_cnt = np.unique(core_group, return_counts=True)
    order = sorted(range(g_ids.size), key=lambda i: (-g_cnt[i], g_ids[i]))
    remap = {int(g_ids[i]): r for r, i in enumerate(order)}
    core_ids = np.array([remap[int(g)] for g in core_group], dtype=np.int64)
    ids = np.empty(N, dtype=np.int64)
    ids[core] = core_ids
    rest = np.setdiff1d(np.arange(N), core, assume_unique=False)
    if rest.size:
        joint_rest = np.concatenate([feat[rest], cfg.position_weight * pos[rest] / extent], axis=1)
        _, nn = cKDTree(joint).query(joint_rest, k=1)
        ids[rest] = core_ids[nn]
    return torch.from_numpy(ids)


# ------------------------------------------------------------------------------------------- colourings
def instance_palette(n: int, seed: int = 7) -> Tensor:
    """[n, 3] distinct colours for ids 0..n-1 (golden-ratio hues), deterministic."""
    i = torch.arange(max(n, 1), dtype=torch.float64)
    h = (i * 0.618033988749895 + seed * 0.1) % 1.0
    s = 0.55 + 0.4 * ((i * 0.37) % 1.0)
    v = 0.65 + 0.35 * ((i * 0.53) % 1.0)
    k = torch.stack([(5 + h * 6) % 6, (3 + h * 6) % 6, (1 + h * 6) % 6], -1)
    rgb = v[:, None] - v[:, None] * s[:, None] * torch.clamp(torch.minimum(k, 4 - k), 0, 1)
    return rgb.float()[:n]


def colorize_ids(ids: Tensor, num_ids: int) -> Tensor:
    """[..., 3] colours of an id map (ids < 0 black)."""
    pal = instance_palette(max(num_ids, 1)).to(ids.device)
    out = pal[ids.clamp(min=0) % max(num_ids, 1)]
    return torch.where((ids < 0)[..., None], torch.zeros_like(out), out)


def feature_projection(features: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
    """PCA of per-Gaussian features: (mean [F], basis [F,3], scale [3]) mapping features to 3 channels in ~[0,1]."""
    f = features.detach().float()
    mu = f.mean(0)
    x = f - mu
    if f.shape[0] < 2:
        basis = torch.eye(f.shape[1], 3, device=f.device)
    else:
        _, _, V = torch.pca_lowrank(x, q=min(3, f.shape[1]), center=False)
        basis = torch.zeros(f.shape[1], 3, device=f.device)
        basis[:, : V.shape[1]] = V
    proj = x @ basis
    scale = proj.abs().quantile(0.99, dim=0).clamp(min=1e-6) if f.shape[0] > 1 else torch.ones(3, device=f.device)
    return mu, basis, scale


# ------------------------------------------------------------------------------------------- superpoints
def spatial_superpoints(means: Tensor, groups: Tensor, points_per_superpoint: int = 40, seed: int = 0) -> Tensor:
    """[N] int64 ids of compact spatial groups of about ``points_per_superpoint`` Gaussians, never straddling two
    ``groups`` (e.g. instance ids; -1 stays -1): farthest-point centres per group, nearest-centre assignment.
    Deterministic for fixed inputs and seed."""
    from scipy.spatial import cKDTree  # deferred: as above

    pos = means.detach().double().cpu().numpy()
    grp = groups.reshape(-1).long().cpu().numpy()
    out = np.full(grp.shape[0], -1, dtype=np.int64)
    rng = np.random.default_rng(seed)
    nxt = 0
    for gid in np.unique(grp[grp >= 0]):
        idx = np.nonzero(grp == gid)[0]
        k = max(1, int(round(idx.size / max(points_per_superpoint, 1))))
        cen = _farthest_point_sample(pos[idx], k, first=int(rng.integers(idx.size)))
        _, lab = cKDTree(pos[idx][cen]).query(pos[idx], k=1)
        used, lab = np.unique(np.asarray(lab).reshape(-1), return_inverse=True)
        out[idx] = nxt + lab
        nxt += used.size
    return torch.from_numpy(out)
