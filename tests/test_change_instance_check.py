"""Collapsed instance ids are detected and the gating falls back to spatial superpoints (change.instance_check)."""

import torch

from plenoci_ns.change.instance_check import InstanceCheckConfig, gating_ids, instance_stats
from plenoci_ns.render import Gaussians
from plenoci_ns.splat.instance import spatial_superpoints
from scenes import change_scene


def test_good_ids_are_kept_and_collapsed_ids_split_into_superpoints():
    g = change_scene(dtype=torch.float32)  # plane (id 0, 3600 Gaussians) + two boxes (600 each)
    ids, info = gating_ids(g, InstanceCheckConfig())
    assert info["path"] == "instances" and torch.equal(ids, g.instance_ids)
    collapsed = Gaussians(g.means, g.quats, g.scales, g.opacities, g.features_dc, g.features_rest,
                          instance_ids=torch.zeros(len(g), dtype=torch.long))
    ids, info = gating_ids(collapsed, InstanceCheckConfig())
    assert info["path"] == "superpoints" and "collapsed" in info["reason"] and info["largest_share"] == 1.0
    assert instance_stats(ids, collapsed.opacity())["largest_share"] < 0.05
    ids2, _ = gating_ids(collapsed, InstanceCheckConfig())
    assert torch.equal(ids, ids2)  # deterministic
    forced, info = gating_ids(g, InstanceCheckConfig(path="superpoints"))
    assert info["path"] == "superpoints"
    # superpoints never straddle two instances
    for sp in forced.unique():
        assert g.instance_ids[forced == sp].unique().numel() == 1


def test_superpoints_are_compact_and_about_the_asked_size():
    g = change_scene(dtype=torch.float32)
    sp = spatial_superpoints(g.means, g.instance_ids, 40)
    sizes = torch.bincount(sp)
    assert abs(float(sizes.float().mean()) - 40) < 8
    ext = max(float((g.means[sp == k].amax(0) - g.means[sp == k].amin(0)).max()) for k in range(0, int(sp.max()) + 1, 7))
    assert ext < 0.6  # the plane is 3 m wide: a superpoint is a small patch of it
