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
    every step is below the merge distance, so single linkage would chain all into one instance; centroid linkage
    keeps two, and the bridge layers join the side they are closest to."""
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
    assert ids.unique().numel() == 2
    assert adjusted_rand_score(labels.numpy(), ids.numpy()) > 0.9
