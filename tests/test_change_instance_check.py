"""Collapsed instance ids are detected and the gating falls back to spatial superpoints (change.instance_check)."""

import torch

from plenoci_ns.change.instance_check import InstanceCheckConfig, gating_ids, instance_stats, use_pairwise2d
from plenoci_ns.render import Gaussians
from plenoci_ns.splat.instance import spatial_superpoints
from scenes import change_scene


def test_good_ids_are_kept_and_collapsed_ids_split_into_superpoints():
    g = change_scene(dtype=torch.float32)  # plane (id 0, 3600 Gaussians) + two boxes (600 each)
    ids, info = gating_ids(g, InstanceCheckConfig())
    assert info["path"] == "instances" and torch.equal(ids, g.instance_ids)
    collapsed = Gaussians(g.means, g.quats, g.scales, g.opacities, g.features_dc, g.features_rest,
                          instance_ids=torch.zeros(len(g), dtype=torch.long))
    ids, info = gating_ids(g, InstanceCheckConfig())
    assert not use_pairwise2d([info])
    ids, info = gating_ids(collapsed, InstanceCheckConfig())  # default fallback: the pairwise 2D baseline
    assert info["path"] == "pairwise2d" and info["collapsed"] and "collapsed" in info["reason"]
    assert info["largest_share"] == 1.0 and use_pairwise2d([{"path": "instances"}, info])
    ids, info = gating_ids(collapsed, InstanceCheckConfig(collapsed_fallback="superpoints"))
    assert info["path"] == "superpoints" and info["collapsed"]
    assert instance_stats(ids, collapsed.opacity())["largest_share"] < 0.05
    ids2, _ = gating_ids(collapsed, InstanceCheckConfig(collapsed_fallback="superpoints"))
    assert torch.equal(ids, ids2)  # deterministic
    _, info = gating_ids(collapsed, InstanceCheckConfig(path="instances"))
    assert info["path"] == "instances"  # the paper's rule when asked for, collapsed or not
    forced, info = gating_ids(g, InstanceCheckConfig(path="superpoints"))
    assert info["path"] == "superpoints" and not info["collapsed"]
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


def test_large_instances_are_split_into_superpoints_and_objects_keep_their_ids():
    """split_large_share: the plane (75 % of the Gaussians) is gated as superpoints inside it; the boxes keep
    their ids; 1.0 (the global preset's value) changes nothing; the preset value is what gating_ids uses."""
    from plenoci_ns.change.instance_check import preset_instance_check, split_large

    g = change_scene(dtype=torch.float32)  # plane (id 0, 3600 Gaussians) + two boxes (600 each)
    ids, split = split_large(g.instance_ids, g.means, g.opacity(), 0.5)
    assert split == [0]
    box = g.instance_ids > 0
    assert torch.equal(ids[box], g.instance_ids[box])
    plane_sp = ids[~box].unique()
    assert plane_sp.numel() > 50 and int(plane_sp.min()) > int(g.instance_ids.max())
    same, none = split_large(g.instance_ids, g.means, g.opacity(), 1.0)
    assert none == [] and torch.equal(same, g.instance_ids)
    assert preset_instance_check()["split_large_share"] == 1.0
    ids2, info = gating_ids(g, InstanceCheckConfig(split_large_share=0.5))
    assert info["split_instances"] == [0] and torch.equal(ids2, ids) and "superpoints" in info["reason"]
    _, info = gating_ids(g, InstanceCheckConfig())
    assert info["split_instances"] == []
