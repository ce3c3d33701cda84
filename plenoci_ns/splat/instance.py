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
from typing import Dict, List, Literal, Optional, Sequence, Tuple, Type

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
    points_per_superpoint: int = 8
    """About this many Gaussians per superpoint (the over-segmentation follows the model's size). 8, not the 40 of
    sessions 7-20: with 40 a small object is one or two superpoints that also hold floor Gaussians, and at longer
    training those objects merge into the background (GPU calib models at 2000 steps: 33 of 130 objects ok, 46
    merged; at 8: 74 ok, 4 merged; calib mIoU 0.467 -> 0.895). Smaller still (2-6) holds more objects on large
    models but breaks small ones (the 844-Gaussian box scene's held-out ARI 0.51-0.64). Chosen on calib only by a
    rule written first (BENCHMARKS.md, "Superpoints of 8", benchmarks/results_decision_rules_clustering_s21_*)."""
    min_superpoints: int = 32
    """At least this many superpoints (small models)."""
    max_superpoints: int = 16384
    """At most this many superpoints (large models: 131k Gaussians at 8 per superpoint; beyond, superpoints grow)."""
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
    merge_by_masks: bool = True
    """Ours after SAI3D (arXiv 2312.11557), whose multi-view mask affinity public Gaussian-segmentation code uses to
    merge superpoints: before the feature merge, adjacent superpoints are merged by how often the training views'
    instance masks put their pixels in the same mask (`superpoint_mask_affinity`, average linkage), and two groups
    the masks separate in at least ``mask_min_views`` views are never merged by features. Needs the training views
    (the trainer passes them; without them the clustering is feature-only and says so). On by default: on the
    benchmark's calib split (same models) objects ok 68 -> 79 of 130 and mean mIoU 0.868 -> 0.893 with
    ``mask_apart_threshold`` 0.15 (BENCHMARKS.md, "masks' multi-view affinity"); False = features only."""
    mask_affinity_threshold: float = 0.5
    """tau_mask: adjacent groups merge while their mask affinity (mean over co-visible views of the overlap of their
    mask histograms, in [0, 1]) is at least this (SAI3D's thres_connect default, 0.5)."""
    mask_min_views: int = 2
    """Views in which both groups show at least ``mask_min_pixels`` labelled pixels before the affinity counts."""
    mask_min_pixels: int = 2
    """Labelled pixels a superpoint must dominate in a view to take part in that view's affinity."""
    mask_split_superpoints: bool = True
    """Split superpoints whose Gaussians the masks put in different masks (`split_superpoints_by_masks`)."""
    mask_apart_threshold: Optional[float] = 0.15
    """Groups whose mask affinity is below this (over >= ``mask_min_views`` views) are never merged by features
    (None: ``mask_affinity_threshold``). Lower keeps apart only what the masks clearly separate: the classical masks
    cut textured objects into colour pieces whose affinity is partial (0.43 for one box), and keeping those apart
    split the objects (calib: tau_mask as the apart threshold gained nothing, 0.15 gained 11 objects)."""
    mask_refine_gaussians: Literal["off", "any", "larger", "apart"] = "off"
    """Ours (candidates R, R2 and R3, issue 10; off): after the groups are formed, each Gaussian's mask in each view (the
    mode of the labelled pixels it dominates) is compared with every group's majority mask in that view
    (`refine_groups_by_masks`); a Gaussian that agrees with its own group in fewer than half of the views where it
    has a mask, and more often with a group it touches (k-NN), moves there: to any such group ('any', R) or only
    to a group larger than its own ('larger', R2: an object gives back the floor and rug Gaussians around its base
    and never takes Gaussians in). R on calib_12..23: objects ok 110 -> 125 of 136, rods 21 -> 35 of 37, but mIoU
    0.876 -> 0.838, because small objects' instances took in floor Gaussians (BENCHMARKS.md, "Per-Gaussian
    refinement by the masks"). 'apart' (R3): the Gaussians R2 would move leave their group as R2's do, but form a
    group of their own per (group left, group joined) instead of joining the larger group, so that group keeps its
    Gaussians and its evidence as without the refinement. R3 failed its rule
    (benchmarks/results_decision_rules_refineR3_s32_2026-12-25.md): objects ok +29 over four calib sets, but
    seed-2032 calib_01_add 0.985 -> 0.694, where a new small group of rug Gaussians under the added panel crossed
    every gate (BENCHMARKS.md "Candidate R3")."""
    vote_masks: Literal["unbanded", "training"] = "unbanded"
    """Which masks vote: 'unbanded' (classical masks: the training masks' segmentation without the unlabelled
    ``classical_boundary_px`` / ``geometric_boundary_px`` band, which erases most pixels of a thin object; computed
    once and cached beside the training masks; SAM and folder masks are used as they are) or 'training' (the masks
    the loss used; for frames with a depth map the same as 'unbanded' at the default ``geometric_boundary_px`` 0)."""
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


def _roots(parent: np.ndarray) -> np.ndarray:
    """Each node's root in a union-find ``parent`` array (both linkages below)."""
    roots = np.arange(parent.size)
    for i in range(parent.size):
        r = i
        while parent[r] != r:
            r = parent[r]
        roots[i] = r
    return roots


def _centroid_linkage(fsum: np.ndarray, size: np.ndarray, edges: np.ndarray, max_dist: float,
                      cannot_link: Optional[np.ndarray] = None) -> np.ndarray:
    """Agglomerate nodes along ``edges`` [E,2], closest group means first, while the distance of the two groups'
    mean features is below ``max_dist``; after a merge the group's mean is the size-weighted mean of its members.
    Two groups containing a ``cannot_link`` [C,2] pair are never merged. Returns each node's group root."""
    K = size.shape[0]
    fsum, size = fsum.copy(), size.astype(np.float64).copy()
    parent = np.arange(K)
    version = np.zeros(K, dtype=np.int64)
    nbrs = [set() for _ in range(K)]
    for i, j in edges.tolist():
        if i != j:
            nbrs[i].add(j)
            nbrs[j].add(i)
    forbid = [set() for _ in range(K)]
    if cannot_link is not None:
        for i, j in np.asarray(cannot_link).reshape(-1, 2).tolist():
            if i != j:
                forbid[i].add(j)
                forbid[j].add(i)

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
        if j in forbid[i]:
            continue  # the masks keep these two groups apart
        a, b = (i, j) if i < j else (j, i)  # keep the smaller index as the root (deterministic)
        parent[b] = a
        fsum[a] += fsum[b]
        size[a] += size[b]
        version[a] += 1
        forbid[a] |= forbid[b]
        for c in forbid[b]:
            forbid[c].discard(b)
            forbid[c].add(a)
        forbid[b] = set()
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
    return _roots(parent)


@dataclass
class MaskVotes:
    """One training view for mask-affinity merging: per pixel the dominant Gaussian (``argmax alpha_i T_i``, -1:
    none) and the view's instance-mask id (-1: unlabelled). Both [P] int64 (the view's pixels, flattened)."""

    dominant: np.ndarray
    mask: np.ndarray


@torch.no_grad()
def mask_votes(gaussians, views, *, backend: str = "auto", culling: str = "gsplat", **render_kw) -> List[MaskVotes]:
    """`MaskVotes` of ``views`` (pairs of a `plenoci_ns.render.Camera` and its [H, W] instance mask, -1 unlabelled)
    for ``gaussians``: one render per view for the dominant primitive of every pixel."""
    from plenoci_ns.render import render  # deferred: the renderer imports this package's siblings

    out = []
    for cam, mask in views:
        m = mask.detach().cpu().numpy() if isinstance(mask, Tensor) else np.asarray(mask)
        if m.shape != (cam.height, cam.width):
            raise ValueError(f"instance mask is {m.shape[1]}x{m.shape[0]}, its view {cam.width}x{cam.height}: the "
                             "mask-affinity merge needs masks at the views' resolution")
        r = render(gaussians, cam.to(gaussians.device), backend=backend, culling=culling, **render_kw)
        out.append(MaskVotes(r["dominant_id"].reshape(-1).cpu().numpy().astype(np.int64), m.reshape(-1).astype(np.int64)))
    return out


def superpoint_mask_affinity(sp_of: np.ndarray, K: int, votes: Sequence[MaskVotes], pairs: np.ndarray,
                             min_pixels: int = 2) -> Tuple[np.ndarray, np.ndarray]:
    """Per view, each superpoint's histogram over the view's masks (pixels it dominates, unlabelled pixels left
    out); for each superpoint pair [E,2] the summed overlap ``sum_k min(p_a(k), p_b(k))`` over the views where
    both have at least ``min_pixels`` labelled pixels, and the number of those views (SAI3D's similarity and
    confidence sums, with a histogram overlap for the label agreement). ``sp_of`` [N]: superpoint of each
    Gaussian (-1: none). Returns (similarity sum [E], co-visible views [E])."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    sim = np.zeros(pairs.shape[0])
    conf = np.zeros(pairs.shape[0])
    if pairs.shape[0] == 0:
        return sim, conf
    for v in votes:
        ok = (v.dominant >= 0) & (v.mask >= 0)
        s = sp_of[v.dominant[ok]]
        k = v.mask[ok][s >= 0]
        s = s[s >= 0]
        if s.size == 0:
            continue
        uk, kinv = np.unique(k, return_inverse=True)
        hist = np.zeros((K, uk.size))
        np.add.at(hist, (s, kinv), 1.0)
        n = hist.sum(1)
        seen = n >= max(min_pixels, 1)
        both = seen[pairs[:, 0]] & seen[pairs[:, 1]]
        if not both.any():
            continue
        p = hist / np.maximum(n, 1.0)[:, None]
        a, b = pairs[both, 0], pairs[both, 1]
        sim[both] += np.minimum(p[a], p[b]).sum(1)
        conf[both] += 1.0
    return sim, conf


def _mode_per_row(rows: np.ndarray, cols: np.ndarray, n_rows: int) -> np.ndarray:
    """[n_rows] the most frequent ``cols`` value of each row over the pairs (rows[i], cols[i]) (ties: the smallest
    value; -1 for rows with no pair). ``cols`` are small non-negative ints (e.g. a view's compacted mask ids)."""
    M = int(cols.max()) + 1
    key, cnt = np.unique(rows * M + cols, return_counts=True)
    r, c = key // M, key % M
    order = np.lexsort((-cnt, r))
    first = np.ones(order.size, bool)
    first[1:] = r[order][1:] != r[order][:-1]
    out = np.full(n_rows, -1, dtype=np.int64)
    out[r[order][first]] = c[order][first]
    return out


def _view_modes(votes: Sequence[MaskVotes], group_of: np.ndarray, n_groups: int):
    """Per view of ``votes``: (each Gaussian's mode mask [N], each group's majority mask [n_groups]), over the
    labelled pixels dominated by Gaussians with a group (``group_of`` [N] >= 0); mask ids are the view's compacted
    ids, -1 where a Gaussian or group has no such pixel. Views without any such pixel are skipped."""
    N = group_of.shape[0]
    for v in votes:
        ok = (v.dominant >= 0) & (v.mask >= 0)
        g = v.dominant[ok]
        k = v.mask[ok]
        keep = group_of[g] >= 0
        g, k = g[keep], k[keep]
        if g.size == 0:
            continue
        _, kinv = np.unique(k, return_inverse=True)
        yield _mode_per_row(g, kinv, N), _mode_per_row(group_of[g], kinv, n_groups)


def split_superpoints_by_masks(sp_of: np.ndarray, K: int, votes: Sequence[MaskVotes], min_views: int = 2,
                               min_agreement: float = 0.5) -> Tuple[np.ndarray, int]:
    """Superpoints are drawn from features and position, so one can straddle two objects that learnt the same
    feature (a flat object on the floor). Per view, each Gaussian's mask (the mode of the labelled pixels it
    dominates) is compared with its superpoint's majority mask; Gaussians that disagree in more than
    ``1 - min_agreement`` of at least ``min_views`` views leave their superpoint for a new one (one per superpoint).
    ``sp_of`` [N]: superpoint per Gaussian (-1: none). Returns (new sp_of, new number of superpoints)."""
    N = sp_of.shape[0]
    agree = np.zeros(N)
    seen = np.zeros(N)
    for g_mode, s_major in _view_modes(votes, sp_of, K):
        has = g_mode >= 0
        seen[has] += 1.0
        agree[has] += (g_mode[has] == s_major[sp_of[has]])
    move = (seen >= max(min_views, 1)) & (agree < min_agreement * np.maximum(seen, 1.0)) & (sp_of >= 0)
    out = sp_of.copy()
    out[move] = K + sp_of[move]
    used, inv = np.unique(out[out >= 0], return_inverse=True)
    res = np.full(N, -1, dtype=np.int64)
    res[out >= 0] = inv
    return res, int(used.size)


def refine_groups_by_masks(group_of: np.ndarray, votes: Sequence[MaskVotes], nbr_pairs: np.ndarray,
                           min_views: int = 2, max_agreement: float = 0.5, only_to_larger: bool = False,
                           apart: bool = False) -> np.ndarray:
    """One pass of per-Gaussian reassignment by the masks (candidate R, `mask_refine_gaussians`).

    Per view: each Gaussian's mode mask (the labelled pixels it dominates) and each group's majority mask (pixel
    counts of its Gaussians). For Gaussian ``g`` with a mode mask in ``seen_g >= min_views`` views, its agreement
    with group ``H`` is the share of those views in which its mask is ``H``'s majority mask. ``g`` moves to the
    group of highest agreement among the groups of its k-NN neighbours (``nbr_pairs`` [P, 2] Gaussian index pairs)
    when its own group's agreement is below ``max_agreement`` and the other's is higher (ties: stay; among equal
    candidates the smallest group id). ``only_to_larger``: a group is a candidate only when it holds more Gaussians
    than ``g``'s own (R2). ``apart`` (R3): the Gaussians that move form a new group per (group left, group chosen),
    numbered from ``group_of.max() + 1`` in order of those pairs, instead of joining the chosen group. ``group_of``
    [N]: group per Gaussian (-1: none, never moved, never a target). Returns the new [N] groups; decisions use the
    input groups only (one pass, order-free).
    """
    N = group_of.shape[0]
    nbr_pairs = np.asarray(nbr_pairs, dtype=np.int64).reshape(-1, 2)
    ok_pair = (group_of[nbr_pairs[:, 0]] >= 0) & (group_of[nbr_pairs[:, 1]] >= 0) & \
              (group_of[nbr_pairs[:, 0]] != group_of[nbr_pairs[:, 1]])
    cand = np.unique(np.stack([nbr_pairs[ok_pair, 0], group_of[nbr_pairs[ok_pair, 1]]], 1), axis=0)  # (g, H)
    G = int(group_of.max()) + 1 if (group_of >= 0).any() else 0
    if only_to_larger and cand.size:
        size = np.bincount(group_of[group_of >= 0], minlength=G)
        cand = cand[size[cand[:, 1]] > size[group_of[cand[:, 0]]]]
    if cand.size == 0 or not votes:
        return group_of.copy()
    agree_own = np.zeros(N)
    agree_cand = np.zeros(cand.shape[0])
    seen = np.zeros(N)
    cg, ch = cand[:, 0], cand[:, 1]
    for g_mode, h_major in _view_modes(votes, group_of, G):
        has = g_mode >= 0  # only Gaussians with a group have a mode (see _view_modes)
        seen[has] += 1.0
        agree_own[has] += g_mode[has] == h_major[group_of[has]]
        agree_cand += (g_mode[cg] >= 0) & (g_mode[cg] == h_major[ch])
    s = np.maximum(seen, 1.0)
    a_own = agree_own / s
    a_c = agree_cand / s[cand[:, 0]]
    order = np.lexsort((cand[:, 1], -a_c, cand[:, 0]))  # per Gaussian: highest agreement, then smallest group
    first = np.ones(order.size, bool)
    first[1:] = cand[order[1:], 0] != cand[order[:-1], 0]
    best = order[first]
    gb, hb, ab = cand[best, 0], cand[best, 1], a_c[best]
    move = (seen[gb] >= max(min_views, 1)) & (a_own[gb] < max_agreement) & (ab > a_own[gb])
    out = group_of.copy()
    if apart and move.any():
        _, new = np.unique(np.stack([group_of[gb[move]], hb[move]], 1), axis=0, return_inverse=True)
        out[gb[move]] = G + new.reshape(-1)
    else:
        out[gb[move]] = hb[move]
    return out


def _affinity_linkage(sim: np.ndarray, conf: np.ndarray, pairs: np.ndarray, K: int, tau: float,
                      min_conf: float) -> np.ndarray:
    """Average linkage on a graph: merge the adjacent pair of groups with the highest affinity ``S_AB / C_AB`` while
    it is at least ``tau`` and ``C_AB >= min_conf``; a merged group's sums with a neighbour are the sums of its two
    parts (so the affinity stays the mean over all member pairs that saw each other). Returns each node's root."""
    parent = np.arange(K)
    version = np.zeros(K, dtype=np.int64)
    S = [dict() for _ in range(K)]
    C = [dict() for _ in range(K)]
    for (i, j), sv, cv in zip(pairs.tolist(), sim.tolist(), conf.tolist()):
        if i == j:
            continue
        for x, y in ((i, j), (j, i)):
            S[x][y] = S[x].get(y, 0.0) + sv
            C[x][y] = C[x].get(y, 0.0) + cv
    heap = []
    for i in range(K):
        for j, c in C[i].items():
            if i < j and c >= min_conf:
                heap.append((-S[i][j] / c, i, j, 0, 0))
    heapq.heapify(heap)
    while heap:
        na, i, j, vi, vj = heapq.heappop(heap)
        if -na < tau:
            break
        if parent[i] != i or parent[j] != j or version[i] != vi or version[j] != vj:
            continue
        a, b = (i, j) if i < j else (j, i)
        parent[b] = a
        version[a] += 1
        for c in list(C[b].keys()):
            if c == a:
                continue
            S[a][c] = S[a].get(c, 0.0) + S[b][c]
            C[a][c] = C[a].get(c, 0.0) + C[b][c]
            S[c][a], C[c][a] = S[a][c], C[a][c]
            del S[c][b], C[c][b]
        S[a].pop(b, None), C[a].pop(b, None)
        S[b], C[b] = {}, {}
        for c, cv in C[a].items():
            if cv >= min_conf:
                heapq.heappush(heap, (-S[a][c] / cv, min(a, c), max(a, c), version[min(a, c)], version[max(a, c)]))
    return _roots(parent)


def _absorb_small_groups(roots: np.ndarray, label: np.ndarray, f_core: np.ndarray, pairs: np.ndarray,
                         min_size: int) -> Tuple[np.ndarray, bool]:
    """One pass of `cluster_instances`' step 4: every group (``roots[label]``) of fewer than ``min_size`` core
    Gaussians joins the group of closest mean feature among those it touches through a k-NN ``pairs`` [P,2] row
    of superpoints (ties: the first row). The choices are made on this pass's groups; they are applied in order of
    the small groups' ids, so a small group that chose another small group follows it where that one goes.
    Returns (new roots, whether anything moved)."""
    g_ids, g_inv = np.unique(roots[label], return_inverse=True)
    g_cnt = np.bincount(g_inv)
    is_small = g_cnt < min_size
    if not is_small.any() or g_ids.size == 1 or pairs.size == 0:
        return roots, False
    g_mean = np.zeros((g_ids.size, f_core.shape[1]))
    np.add.at(g_mean, g_inv, f_core)
    g_mean /= g_cnt[:, None]
    rp = np.searchsorted(g_ids, roots[pairs])  # [P,2] group index of each pair's two superpoints
    rows = np.arange(rp.shape[0])
    cand = []  # (small group, other group, row) for both directions of every row between two groups
    for a, b in ((0, 1), (1, 0)):
        sel = is_small[rp[:, a]] & (rp[:, a] != rp[:, b])
        cand.append(np.stack([rp[sel, a], rp[sel, b], rows[sel]], 1))
    cand = np.concatenate(cand, 0)
    if cand.size == 0:
        return roots, False
    d = np.linalg.norm(g_mean[cand[:, 0]] - g_mean[cand[:, 1]], axis=1)
    order = np.lexsort((cand[:, 2], d, cand[:, 0]))  # per small group: the closest, then the first row
    first = np.ones(order.size, bool)
    first[1:] = cand[order[1:], 0] != cand[order[:-1], 0]
    best = cand[order[first]]
    gmap = g_ids.copy()  # group index -> its root superpoint id after the moves
    for g, other in best[:, :2].tolist():  # ascending small-group ids, as the moves are chained
        gmap[gmap == g_ids[g]] = g_ids[other]
    pos = np.clip(np.searchsorted(g_ids, roots), 0, g_ids.size - 1)
    return np.where(g_ids[pos] == roots, gmap[pos], roots), True


def cluster_instances(means: Tensor, features: Tensor, opacities: Tensor,
                      config: Optional[InstanceClusteringConfig] = None,
                      votes: Optional[Sequence[MaskVotes]] = None) -> Tensor:
    """Cluster Gaussians into instance ids (see `InstanceClusteringConfig`). Deterministic for fixed inputs/seed.
    ``votes``: the training views' `MaskVotes`, used when ``config.merge_by_masks`` is on."""
    from scipy.spatial import cKDTree  # deferred: scipy.spatial is slow to import (change.* imports this module)

    cfg = config or InstanceClusteringConfig()
    if cfg.mask_refine_gaussians not in ("off", "any", "larger", "apart"):  # before any work
        raise ValueError(f"clustering.mask_refine_gaussians is {cfg.mask_refine_gaussians!r}: one of off, any, larger, "
                         "apart")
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
    use_masks = cfg.merge_by_masks and bool(votes)
    if use_masks:
        sp_of = np.full(N, -1, dtype=np.int64)  # superpoint of every Gaussian (-1: not a core Gaussian)
        sp_of[core] = label
        if cfg.mask_split_superpoints:  # superpoints straddling two masks: split
            sp_of, K = split_superpoints_by_masks(sp_of, K, votes, cfg.mask_min_views)
            label = sp_of[core]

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

    # 3. bottom-up aggregation: centroid linkage over adjacent superpoints; with mask votes, first average linkage
    #    of the masks' affinity, then the feature merge over the resulting groups, never across a mask separation
    if use_masks:
        sim, conf = superpoint_mask_affinity(sp_of, K, votes, adjacent, cfg.mask_min_pixels)
        r1 = _affinity_linkage(sim, conf, adjacent, K, cfg.mask_affinity_threshold, cfg.mask_min_views)
        g1, ginv = np.unique(r1, return_inverse=True)  # stage-1 groups; g1[g] is the group's root superpoint
        gsum = np.zeros((g1.size, feat.shape[1]))
        np.add.at(gsum, ginv, fsum)
        gcnt = np.bincount(ginv, weights=counts, minlength=g1.size)
        ga, gb = ginv[adjacent[:, 0]], ginv[adjacent[:, 1]]
        key = np.minimum(ga, gb) * g1.size + np.maximum(ga, gb)
        inter = ga != gb
        uk, kinv = np.unique(key[inter], return_inverse=True)
        s_g = np.bincount(kinv, weights=sim[inter], minlength=uk.size)
        c_g = np.bincount(kinv, weights=conf[inter], minlength=uk.size)
        gpairs = np.stack([uk // g1.size, uk % g1.size], 1)
        t_apart = cfg.mask_affinity_threshold if cfg.mask_apart_threshold is None else cfg.mask_apart_threshold
        apart = (c_g >= cfg.mask_min_views) & (s_g < t_apart * np.maximum(c_g, 1e-12))
        r2 = _centroid_linkage(gsum, gcnt, gpairs, cfg.merge_feature_distance, cannot_link=gpairs[apart])
        roots = g1[r2[ginv]]
    else:
        roots = _centroid_linkage(fsum, counts, adjacent, cfg.merge_feature_distance)

    # 4. small groups join their adjacent group of closest mean feature (any k-NN contact counts here)
    for _ in range(4):
        roots, changed = _absorb_small_groups(roots, label, f_core, pairs, cfg.min_cluster_size)
        if not changed:
            break

    core_group = roots[label]
    if use_masks and cfg.mask_refine_gaussians != "off":  # 4b. (R, R2) Gaussians the masks put with a neighbour group
        gid = np.full(N, -1, dtype=np.int64)
        _, gid[core] = np.unique(core_group, return_inverse=True)
        nb_pairs = np.stack([np.repeat(core, nbr.shape[1]), core[nbr.reshape(-1)]], 1)
        gid = refine_groups_by_masks(gid, votes, nb_pairs, cfg.mask_min_views,
                                     only_to_larger=cfg.mask_refine_gaussians in ("larger", "apart"),
                                     apart=cfg.mask_refine_gaussians == "apart")
        core_group = gid[core]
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
