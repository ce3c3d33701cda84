"""Contrastive instance loss and the clustering of Gaussians into instance ids."""

from __future__ import annotations

import numpy as np
import torch
from sklearn.metrics import adjusted_rand_score

from plenoci_ns.splat.instance import (
    InstanceClusteringConfig,
    cluster_instances,
    colorize_ids,
    contrastive_instance_loss,
    instance_palette,
)


def test_loss_is_low_for_separated_features_and_trains_them_apart():
    H, W = 20, 30
    masks = torch.zeros(H, W, dtype=torch.long)
    masks[:, 15:] = 1
    masks[:3] = -1  # unlabelled rows are ignored
    good = torch.zeros(H, W, 4)
    good[..., 0] = masks.clamp(min=0).float() * 2.0
    g = torch.Generator().manual_seed(0)
    low, st = contrastive_instance_loss(good, masks, generator=g)
    assert st["num_masks"] == 2 and float(low) < 1e-6
    f = (0.01 * torch.randn(H, W, 4, generator=g)).requires_grad_()
    opt = torch.optim.Adam([f], lr=0.05)
    first = None
    for _ in range(150):
        loss, st = contrastive_instance_loss(f, masks, margin=1.0, generator=g)
        first = float(loss) if first is None else first
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert float(loss) < 0.05 * first
    m0 = f.detach()[masks == 0].mean(0)
    m1 = f.detach()[masks == 1].mean(0)
    assert float((m0 - m1).norm()) > 0.9


def test_loss_handles_no_labels():
    f = torch.randn(5, 5, 3, requires_grad=True)
    loss, st = contrastive_instance_loss(f, torch.full((5, 5), -1))
    loss.backward()
    assert float(loss) == 0.0 and st["num_masks"] == 0


def _blobs(seed=0):
    """Three touching boxes of points (two share a feature but are far apart), features with noise."""
    g = torch.Generator().manual_seed(seed)
    parts, feats, labels = [], [], []
    spec = [((0.0, 0.0, 0.0), 0, 0), ((0.55, 0.0, 0.0), 1, 1), ((3.0, 0.0, 0.0), 0, 2)]
    for centre, fcls, lab in spec:
        n = 400
        parts.append(torch.tensor(centre) + torch.rand(n, 3, generator=g) * 0.5)
        base = torch.zeros(n, 6)
        base[:, fcls] = 1.0
        feats.append(base + 0.05 * torch.randn(n, 6, generator=g))
        labels.append(torch.full((n,), lab))
    return torch.cat(parts), torch.cat(feats), torch.cat(labels)


def test_clustering_separates_by_feature_and_by_space():
    means, feats, labels = _blobs()
    ids = cluster_instances(means, feats, torch.full((len(means),), 0.9), InstanceClusteringConfig())
    assert ids.dtype == torch.int64 and ids.shape == labels.shape
    # adjacent boxes with different features split; same feature but not adjacent also split
    assert adjusted_rand_score(labels.numpy(), ids.numpy()) > 0.95
    assert ids.unique().numel() == 3
    # ids are numbered by size, deterministic
    ids2 = cluster_instances(means, feats, torch.full((len(means),), 0.9), InstanceClusteringConfig())
    assert torch.equal(ids, ids2)


def test_transparent_gaussians_take_the_nearest_cluster():
    means, feats, labels = _blobs()
    opa = torch.full((len(means),), 0.9)
    opa[::7] = 0.001
    ids = cluster_instances(means, feats, opa, InstanceClusteringConfig())
    assert adjusted_rand_score(labels.numpy(), ids.numpy()) > 0.95


def test_palette_and_colorize():
    pal = instance_palette(20)
    assert pal.shape == (20, 3) and float(pal.min()) >= 0 and float(pal.max()) <= 1
    assert len({tuple(np.round(c, 3)) for c in pal.numpy()}) == 20
    img = colorize_ids(torch.tensor([[0, 1], [-1, 19]]), 20)
    assert img.shape == (2, 2, 3) and float(img[1, 0].abs().sum()) == 0.0


def test_boundary_features_do_not_chain_objects_into_one():
    """Two touching boxes (features 0 and 1.2 apart) with two bridge layers of intermediate features (0.4, 0.8):
    every step is below the merge distance, so single linkage chains all into one instance; centroid linkage keeps
    the two boxes apart (the bridge may join a side or stay a small instance of its own)."""
    g = torch.Generator().manual_seed(3)
    parts, feats, labels = [], [], []
    # x-slabs: box A [0,0.5), bridge 1 [0.5,0.56), bridge 2 [0.56,0.62), box B [0.62,1.12)
    for x0, w, f, lab, n in ((0.0, 0.5, 0.0, 0, 600), (0.5, 0.06, 0.4, 0, 80), (0.56, 0.06, 0.8, 1, 80),
                             (0.62, 0.5, 1.2, 1, 600)):
        p = torch.rand(n, 3, generator=g) * torch.tensor([w, 0.5, 0.5]) + torch.tensor([x0, 0.0, 0.0])
        parts.append(p)
        base = torch.zeros(n, 4)
        base[:, 0] = f
        feats.append(base + 0.02 * torch.randn(n, 4, generator=g))
        labels.append(torch.full((n,), lab))
    means, feats, labels = torch.cat(parts), torch.cat(feats), torch.cat(labels)
    ids = cluster_instances(means, feats, torch.full((len(means),), 0.9), InstanceClusteringConfig())
    box_a, box_b = ids[:600], ids[-600:]
    ia, ib = int(box_a.mode().values), int(box_b.mode().values)
    assert ia != ib, "the two boxes were chained into one instance"
    assert (box_a == ia).float().mean() > 0.95 and (box_b == ib).float().mean() > 0.95
    assert ids.unique().numel() <= 3


def _rod_on_floor(seed=0):
    """A floor slab (feature 0) and a rod lying just above it whose two halves learnt different features (1.2 and
    2.4 on one axis): feature distances alone split the rod into two instances."""
    g = torch.Generator().manual_seed(seed)
    floor = torch.rand(600, 3, generator=g) * torch.tensor([2.0, 2.0, 0.02])
    t = torch.linspace(0.2, 1.8, 120)
    rod = torch.stack([t, torch.full_like(t, 1.0), torch.full_like(t, 0.05)], 1) + 0.01 * torch.randn(120, 3, generator=g)
    feats = torch.zeros(720, 4)
    feats[600:660, 0] = 1.2
    feats[660:, 0] = 2.4
    feats += 0.02 * torch.randn(720, 4, generator=g)
    labels = torch.cat([torch.zeros(600, dtype=torch.long), torch.ones(120, dtype=torch.long)])
    return torch.cat([floor, rod]), feats, labels


def _votes_from_labels(labels, n_views=4, pixels_each=2, drop=None):
    """MaskVotes as if every Gaussian dominated ``pixels_each`` pixels of each view, with the view's mask id of its
    true object (ids differ from view to view, as masks of independent images do). ``drop``: Gaussian indices
    whose pixels are unlabelled (-1) in every view."""
    from plenoci_ns.splat.instance import MaskVotes

    lab = labels.numpy()
    out = []
    for v in range(n_views):
        dom = np.repeat(np.arange(lab.size), pixels_each)
        mask = np.repeat((lab + 3 * v + 1) % 7, pixels_each).astype(np.int64)
        if drop is not None:
            mask[np.isin(dom, drop)] = -1
        out.append(MaskVotes(dom.astype(np.int64), mask))
    return out


def test_mask_affinity_merges_an_object_the_features_split():
    means, feats, labels = _rod_on_floor()
    opa = torch.full((len(means),), 0.9)
    base = InstanceClusteringConfig(merge_by_masks=False)
    ids0 = cluster_instances(means, feats, opa, base)
    rod0 = ids0[600:]
    assert (rod0 == rod0.mode().values).float().mean() < 0.8, "the features alone should split the rod"
    cfg = InstanceClusteringConfig(merge_by_masks=True, mask_apart_threshold=None)
    votes = _votes_from_labels(labels)
    ids = cluster_instances(means, feats, opa, cfg, votes=votes)
    rod, floor = ids[600:], ids[:600]
    ir, fl = int(rod.mode().values), int(floor.mode().values)
    assert ir != fl
    assert (rod == ir).float().mean() > 0.95 and (floor == fl).float().mean() > 0.95
    assert torch.equal(ids, cluster_instances(means, feats, opa, cfg, votes=votes))  # deterministic
    # without votes, or with the switch off, the clustering is the feature-only one
    assert torch.equal(cluster_instances(means, feats, opa, cfg), ids0)
    assert torch.equal(cluster_instances(means, feats, opa, base, votes=votes), ids0)


def test_masks_keep_apart_what_the_features_would_merge():
    """An object whose features equal the floor's merges into it by features; masks that separate them in every
    view keep it apart (cannot-link), and unlabelled pixels give no evidence either way."""
    means, feats, labels = _rod_on_floor()
    feats = feats.clone()
    feats[600:, 0] = 0.0  # the rod learnt the floor's feature
    opa = torch.full((len(means),), 0.9)
    ids0 = cluster_instances(means, feats, opa, InstanceClusteringConfig(merge_by_masks=False))
    assert (ids0[600:] == int(ids0[:600].mode().values)).float().mean() > 0.5, "features alone merge rod and floor"
    cfg = InstanceClusteringConfig(merge_by_masks=True, mask_apart_threshold=None)
    ids = cluster_instances(means, feats, opa, cfg, votes=_votes_from_labels(labels))
    assert not bool((ids[600:] == int(ids[:600].mode().values)).any())
    # mask_apart_threshold 0: nothing is kept apart, the feature merge joins them again
    ids_0 = cluster_instances(means, feats, opa, InstanceClusteringConfig(merge_by_masks=True, mask_apart_threshold=0.0),
                              votes=_votes_from_labels(labels))
    assert (ids_0[600:] == int(ids_0[:600].mode().values)).float().mean() > 0.5
    # the rod's pixels unlabelled in every view: no evidence, the feature merge decides as before
    ids_u = cluster_instances(means, feats, opa, cfg, votes=_votes_from_labels(labels, drop=np.arange(600, 720)))
    assert torch.equal(ids_u, ids0)


def test_superpoint_mask_affinity_counts_only_covisible_labelled_views():
    from plenoci_ns.splat.instance import MaskVotes, superpoint_mask_affinity

    sp_of = np.array([0, 0, 1, 1, 2, -1])
    pairs = np.array([[0, 1], [0, 2], [1, 2]])
    # view 1: superpoints 0 and 1 in mask 5, superpoint 2 in mask 9; view 2: superpoint 2 unlabelled
    v1 = MaskVotes(np.array([0, 1, 2, 3, 4, 4, 5, -1]), np.array([5, 5, 5, 5, 9, 9, 9, 9]))
    v2 = MaskVotes(np.array([0, 1, 2, 3, 4, 4]), np.array([1, 1, 2, 2, -1, -1]))
    sim, conf = superpoint_mask_affinity(sp_of, 3, [v1, v2], pairs, min_pixels=2)
    np.testing.assert_allclose(conf, [2, 1, 1])
    np.testing.assert_allclose(sim, [1.0, 0.0, 0.0])


def test_mask_votes_pair_dominant_primitives_with_mask_ids():
    import pytest

    from plenoci_ns.render import render
    from plenoci_ns.splat.instance import mask_votes
    from scenes import orbit_camera, random_scene

    g = random_scene(150, sh_degree=0, seed=4)
    cam = orbit_camera(0.5, width=24, height_px=18)
    mask = torch.arange(18 * 24).reshape(18, 24) % 5 - 1  # -1 = unlabelled
    (v,) = mask_votes(g, [(cam, mask)], backend="torch", culling="exact")
    dom = render(g, cam, backend="torch", culling="exact")["dominant_id"].reshape(-1).numpy()
    np.testing.assert_array_equal(v.dominant, dom)
    np.testing.assert_array_equal(v.mask, mask.reshape(-1).numpy())
    assert (v.dominant >= 0).any()
    with pytest.raises(ValueError, match="resolution"):
        mask_votes(g, [(cam, mask[:-1])], backend="torch")


def test_default_apart_threshold_keeps_a_clear_separation():
    """The default (merge_by_masks on, mask_apart_threshold 0.15): masks that separate rod and floor in every view
    (affinity 0) still keep them apart."""
    means, feats, labels = _rod_on_floor()
    feats = feats.clone()
    feats[600:, 0] = 0.0
    opa = torch.full((len(means),), 0.9)
    cfg = InstanceClusteringConfig()
    assert cfg.merge_by_masks and cfg.mask_apart_threshold == 0.15
    ids = cluster_instances(means, feats, opa, cfg, votes=_votes_from_labels(labels))
    assert not bool((ids[600:] == int(ids[:600].mode().values)).any())


def test_refine_groups_by_masks_moves_only_gaussians_the_masks_put_with_a_neighbour():
    """Candidate R: Gaussians 0-9 are a rug group, 10-21 a rod group; 18-21 are rug Gaussians the clustering put in
    the rod (their pixels are in the rug's mask in 3 of 4 views). They move to the rug; a rod Gaussian whose mask
    is the rug's in only 1 of 4 views stays; a Gaussian with no neighbour in the rug group cannot move there."""
    from plenoci_ns.splat.instance import MaskVotes, refine_groups_by_masks

    group = np.array([0] * 10 + [1] * 12)
    truth = np.array([0] * 10 + [1] * 8 + [0] * 4)
    pairs = np.array([[i, j] for i in range(22) for j in range(22) if i != j and abs(i - j) <= 12])
    votes = []
    for v in range(4):
        lab = truth.copy()
        if v == 0:
            lab[18:22] = 1  # one view's mask puts them with the rod
        if v == 1:
            lab[12] = 0  # a rod Gaussian in the rug's mask in one view only
        dom = np.repeat(np.arange(22), 2)
        votes.append(MaskVotes(dom, np.repeat(lab + 5 * v, 2).astype(np.int64)))
    out = refine_groups_by_masks(group, votes, pairs)
    assert out[18:22].tolist() == [0, 0, 0, 0]
    assert out[:18].tolist() == group[:18].tolist()
    # no k-NN pair from 21 to the rug group: 21 stays in the rod; the masks alone never teleport a Gaussian
    far = pairs[~(((pairs[:, 0] == 21) & (pairs[:, 1] < 10)) | ((pairs[:, 1] == 21) & (pairs[:, 0] < 10)))]
    out2 = refine_groups_by_masks(group, votes, far)
    assert out2[21] == 1 and out2[18:21].tolist() == [0, 0, 0]
    # no votes, or unassigned Gaussians (-1): nothing moves, -1 stays -1
    assert np.array_equal(refine_groups_by_masks(group, [], pairs), group)
    g3 = group.copy()
    g3[19] = -1
    out3 = refine_groups_by_masks(g3, votes, pairs)
    assert out3[19] == -1 and out3[18] == 0
    # R2 (only_to_larger): the rug group (10) is smaller than the rod group (12): nothing may move into it
    assert np.array_equal(refine_groups_by_masks(group, votes, pairs, only_to_larger=True), group)
    big_rug = np.array([0] * 30 + [1] * 12)  # 30 rug Gaussians; the rod group holds 38-41, rug Gaussians
    truth_b = np.array([0] * 30 + [1] * 8 + [0] * 4)
    votes_b = []
    for v in range(4):
        lab = truth_b.copy()
        if v == 0:
            lab[38:42] = 1
        votes_b.append(MaskVotes(np.repeat(np.arange(42), 2), np.repeat(lab + 5 * v, 2).astype(np.int64)))
    pairs_b = np.array([[i, j] for i in range(42) for j in range(42) if i != j and abs(i - j) <= 12])
    out_b = refine_groups_by_masks(big_rug, votes_b, pairs_b, only_to_larger=True)
    assert out_b[38:42].tolist() == [0, 0, 0, 0] and out_b[:38].tolist() == big_rug[:38].tolist()
    # R3 (apart): the same Gaussians leave the rod, but as a group of their own (2, the next id); the rug keeps its 30
    out_c = refine_groups_by_masks(big_rug, votes_b, pairs_b, only_to_larger=True, apart=True)
    assert out_c[38:42].tolist() == [2, 2, 2, 2] and out_c[:38].tolist() == big_rug[:38].tolist()


def test_mask_refine_switch_changes_nothing_where_groups_already_follow_the_masks():
    means, feats, labels = _rod_on_floor()
    opa = torch.full((len(means),), 0.9)
    votes = _votes_from_labels(labels)
    base = InstanceClusteringConfig(merge_by_masks=True, mask_apart_threshold=None)
    ids = cluster_instances(means, feats, opa, base, votes=votes)
    ids_r = cluster_instances(means, feats, opa, InstanceClusteringConfig(merge_by_masks=True, mask_apart_threshold=None,
                                                                         mask_refine_gaussians="any"), votes=votes)
    assert torch.equal(ids, ids_r)
