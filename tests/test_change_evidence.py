"""Evidence as ray tables (plenoci_ns.change.evidence): PlenoCI rays are a set, offline pooling equals the online
one, evidence.pt round-trips, the RGB-term switch (channel mean vs the paper's L1)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

import scenes as S
from plenoci_ns.change.evidence import (EvidenceConfig, displace_towards_foreground, gather_evidence,
                                        load_evidence, pool_evidence, save_evidence)
from plenoci_ns.change.features import FeatureConfig, FeatureExtractor
from plenoci_ns.plenoptic import default_config, plenoci

PAPER = EvidenceConfig(min_other_views=0)
"""The paper's pooling (every ray counts): these scenes have no training cameras."""


@pytest.fixture(scope="module")
def setup():
    torch.set_num_threads(1)
    g0 = S.change_scene(n_plane=40, jitter=0.0, seed=0)
    g1 = S.change_scene(box_a=(-0.3, -0.6, 0.2), color_b=(0.15, 0.25, 0.85), n_plane=44, jitter=0.15, seed=1)
    cams = S.ring_cameras(3, radius=2.2, height=1.6, phase=0.2)
    pcfg = dataclasses.replace(default_config(), backend="torch")
    ext = FeatureExtractor(FeatureConfig(backend="fallback"))
    ev = gather_evidence(g0, g1, cams, ext, PAPER, pcfg)
    return g0, g1, cams, pcfg, ext, ev


def _direct_plenoci_pixels(g0, g1, cam, pcfg, cfg):
    """R_0 u R_1 straight from plenoci(): every model's mask pixel, displaced with its own depth, as a set."""
    out = set()
    for g in (g0, g1):
        q = plenoci(g, cam, pcfg)
        yx = torch.nonzero(q["mask"])
        pix = displace_towards_foreground(yx, q["depth"][..., 0], q["alpha"][..., 0], cfg.displacement_px,
                                          cfg.min_depth_grad)
        out |= {tuple(p) for p in pix.tolist()}
    return out


def test_plenoci_rays_are_a_set(setup):
    g0, g1, cams, pcfg, ext, ev = setup
    direct = [_direct_plenoci_pixels(g0, g1, c, pcfg, PAPER) for c in cams]
    assert sum(len(d) for d in direct) > 20
    assert ev.n_plenoci_rays == sum(len(d) for d in direct)
    pooled = sum(float(m.plenoci_count.sum()) for m in ev.models)
    assert pooled <= ev.n_plenoci_rays  # every ray pools into at most one primitive


def test_same_model_twice_counts_each_plenoci_pixel_once(setup):
    g0, _, cams, pcfg, ext, _ = setup
    ev = gather_evidence(g0, g0, cams[:1], ext, PAPER, pcfg)
    one = _direct_plenoci_pixels(g0, g0, cams[0], pcfg, PAPER)
    assert len(one) > 10 and ev.n_plenoci_rays == len(one)  # both masks hold every pixel: one ray each, not two
    assert float(ev.models[0].plenoci_count.sum()) == len(one) and float(ev.models[1].plenoci_count.sum()) == 0


def test_edge_rays_are_the_distinct_displaced_canny_pixels(setup):
    from plenoci_ns.plenoptic.plenoci import canny_edges

    g0, g1, cams, pcfg, ext, ev = setup
    cfg = PAPER
    n = 0
    for c in cams:
        s = set()
        for g in (g0, g1):
            q = plenoci(g, c, pcfg)
            yx = torch.nonzero(canny_edges(q["rgb"], pcfg.canny_low, pcfg.canny_high))
            s |= {tuple(p) for p in displace_towards_foreground(yx, q["depth"][..., 0], q["alpha"][..., 0],
                                                                 cfg.displacement_px, cfg.min_depth_grad).tolist()}
        n += len(s)
    assert ev.n_edge_rays == n


def test_saved_evidence_pools_to_the_same_sums(setup, tmp_path):
    g0, g1, cams, pcfg, ext, ev = setup
    save_evidence(tmp_path / "evidence.pt", ev, g0, g1, PAPER, pcfg, ["a", "b", "c"])
    saved = load_evidence(tmp_path / "evidence.pt")
    assert saved.sample_views == ["a", "b", "c"] and saved.n_gaussians == (len(g0), len(g1))
    assert torch.equal(saved.instance_ids[1], g1.instance_ids.long())
    again = saved.pool()
    for a, b in zip(ev.models, again.models):
        for f in dataclasses.fields(a):
            assert torch.allclose(getattr(a, f.name), getattr(b, f.name), rtol=1e-6, atol=1e-6), f.name
    # a higher tau2 keeps a subset of the PlenoCI rays
    hi = saved.pool(tau2=pcfg.tau2 * 4)
    assert hi.n_plenoci_rays < again.n_plenoci_rays and hi.n_edge_rays == again.n_edge_rays


def test_rgb_error_l1_is_three_times_the_channel_mean(setup):
    _, _, _, _, _, ev = setup
    n0, n1 = (m.count.numel() for m in ev.models)
    only_rgb = dict(w_rgb=0.5, w_feat=0.0)
    mean = pool_evidence(ev.rays, n0, n1, EvidenceConfig(min_other_views=0, **only_rgb))
    l1 = pool_evidence(ev.rays, n0, n1, EvidenceConfig(rgb_error="l1", min_other_views=0, **only_rgb))
    for a, b in zip(mean.models, l1.models):
        assert float(a.delta_sum.sum()) > 0
        assert torch.allclose(b.delta_sum, 3 * a.delta_sum) and torch.equal(a.count, b.count)
    with pytest.raises(ValueError, match="rgb_error"):
        EvidenceConfig(rgb_error="l2")


def test_fixed_array_spacing_switch():
    # 'fixed' with the spacing 'median_depth' would pick gives the same eigenvalues; another spacing differs
    from plenoci_ns.plenoptic.plenoci import median_depth
    from plenoci_ns.render import render

    g = S.occlusion_scene(dtype=torch.float32)
    cam = S.plenoci_camera(32, 24, dtype=torch.float32)
    cfg = dataclasses.replace(default_config(), backend="torch")
    D = median_depth(render(g, cam, backend="torch"), cfg.min_alpha)
    ref = plenoci(g, cam, cfg)["eigenvalues"]
    same = plenoci(g, cam, dataclasses.replace(cfg, array_spacing="fixed", spacing=cfg.baseline_px * D / cam.fx))
    assert torch.allclose(same["eigenvalues"], ref, rtol=1e-4, atol=1e-5)
    other = plenoci(g, cam, dataclasses.replace(cfg, array_spacing="fixed", spacing=4 * cfg.baseline_px * D / cam.fx))
    assert not torch.allclose(other["eigenvalues"], ref, rtol=1e-3, atol=1e-4)
    with pytest.raises(ValueError, match="array_spacing"):
        plenoci(g, cam, dataclasses.replace(cfg, array_spacing="nope"))


def test_grid_rays_add_the_distinct_grid_pixels_and_switch_off_at_pooling(setup):
    """EvidenceConfig.interior_stride (ours): the tables gain the grid pixels as detection rays, a grid pixel that an
    edge ray already reaches counting once; pooled with stride 0 the same tables give the edge-only evidence."""
    g0, g1, cams, pcfg, ext, ev = setup
    cfg = EvidenceConfig(interior_stride=3, min_other_views=0)
    grid = gather_evidence(g0, g1, cams, ext, cfg, pcfg)
    n_expect = 0
    for tab_e, tab_g in zip(ev.rays, grid.rays):
        H, W = tab_g.height, tab_g.width
        pts = {(y, x) for y in range(1, H, 3) for x in range(1, W, 3)}
        assert int(((tab_g.flags & 4) > 0).sum()) == len(pts)
        assert {tuple(p) for p in tab_g.src[(tab_g.flags & 4) > 0].tolist()} == pts
        edge_pix = {tuple(p) for p in tab_e.pix[tab_e.edge_rays()].tolist()}
        n_expect += len(edge_pix | pts)
        assert int(tab_g.edge_rays(interior=True).numel()) == len(edge_pix | pts)
    assert grid.n_edge_rays == n_expect > ev.n_edge_rays
    n0, n1 = (m.count.numel() for m in ev.models)
    off = pool_evidence(grid.rays, n0, n1, PAPER)
    for a, b in zip(ev.models, off.models):
        for f in dataclasses.fields(a):
            assert torch.allclose(getattr(a, f.name), getattr(b, f.name)), f.name
    assert grid.n_plenoci_rays == ev.n_plenoci_rays  # grid rays are never PlenoCI rays


def test_photometric_affine_recovers_an_exposure_change_despite_a_changed_object():
    from plenoci_ns.change.evidence import photometric_affine

    g = torch.Generator().manual_seed(0)
    rgb0 = torch.rand(40, 50, 3, generator=g) * 0.6 + 0.1
    gain, off = torch.tensor([1.3, 1.2, 0.9]), torch.tensor([0.02, -0.01, 0.05])
    rgb1 = gain * rgb0 + off
    rgb1[5:15, 5:20] = torch.tensor([0.9, 0.1, 0.1])  # a repainted object: 7.5 % of the pixels
    a, b = photometric_affine(rgb0, rgb1, torch.ones(40, 50, dtype=torch.bool))
    assert torch.allclose(a, gain, atol=1e-4) and torch.allclose(b, off, atol=1e-4)
    # identity on too few pixels; an unknown mode is refused
    a, b = photometric_affine(rgb0, rgb1, torch.zeros(40, 50, dtype=torch.bool))
    assert torch.equal(a, torch.ones(3)) and torch.equal(b, torch.zeros(3))
    with pytest.raises(ValueError, match="photometric"):
        EvidenceConfig(photometric="gamma")


def test_photometric_gain_recovers_an_exposure_and_leaves_a_recolouring_out():
    from plenoci_ns.change.evidence import photometric_gain

    g = torch.Generator().manual_seed(0)
    rgb0 = torch.rand(40, 50, 3, generator=g) * 0.6 + 0.1
    rgb1 = 1.25 * rgb0
    rgb1[5:15, 5:20] = torch.tensor([0.9, 0.1, 0.1])  # a repainted object: 7.5 % of the pixels
    valid = torch.ones(40, 50, dtype=torch.bool)
    a = photometric_gain(rgb0, rgb1, valid)
    assert a.shape == () and abs(float(a) - 1.25) < 1e-4
    # one gain for every channel: a re-coloured light (a different factor per channel) is left mostly in delta_rgb
    tinted = rgb0 * torch.tensor([1.3, 1.0, 0.7])
    a = photometric_gain(rgb0, tinted, valid)
    assert float((a * rgb0 - tinted).abs().mean()) > 0.5 * float((rgb0 - tinted).abs().mean())
    assert float(photometric_gain(rgb0, rgb1, torch.zeros(40, 50, dtype=torch.bool))) == 1.0


def test_exposure_gain_aligns_an_exposure_change_and_leaves_a_relighting_alone():
    from plenoci_ns.change.evidence import exposure_gain

    g = torch.Generator().manual_seed(1)
    rgb0 = torch.rand(40, 50, 3, generator=g) * 0.6 + 0.1
    valid = torch.ones(40, 50, dtype=torch.bool)
    exposed = 0.82 * rgb0
    exposed[5:15, 5:20] = torch.tensor([0.9, 0.1, 0.1])  # a repainted object
    assert abs(float(exposure_gain(rgb0, exposed, valid)) - 0.82) < 1e-4
    # a re-coloured light (channel gains 0.90 / 0.84 / 0.78) and a dimmer sky (an offset): no alignment
    relit = rgb0 * torch.tensor([0.90, 0.84, 0.78])
    assert float(exposure_gain(rgb0, relit, valid)) == 1.0
    assert float(exposure_gain(rgb0, 0.82 * rgb0 + 0.05, valid)) == 1.0


def test_views_containing_counts_the_cameras_a_point_projects_into():
    from plenoci_ns.change.evidence import views_containing
    from plenoci_ns.render import Camera

    a = Camera.look_at((0.0, -3.0, 0.0), (0.0, 0.0, 0.0), width=40, height=30, fov_deg=60.0, dtype=torch.float64)
    b = Camera.look_at((3.0, 0.0, 0.0), (0.0, 0.0, 0.0), width=40, height=30, fov_deg=60.0, dtype=torch.float64)
    pts = torch.tensor([[0.0, 0.0, 0.0],  # both look at it
                        [0.0, -4.0, 0.0],  # behind a, 53 deg off b's axis (half field of view 30 deg)
                        [0.0, 0.0, 2.0],  # 34 deg above a's axis and b's; vertical half field of view 23 deg
                        [-2.5, 0.0, 0.0]], dtype=torch.float64)  # on b's axis, 40 deg off a's
    assert views_containing(pts, [a, b]).tolist() == [2, 0, 0, 1]
    assert views_containing(pts, []).tolist() == [0, 0, 0, 0]


def test_min_other_views_drops_exactly_the_rays_of_primitives_the_other_capture_did_not_see(setup, tmp_path):
    """EvidenceConfig.min_other_views (ours): rows pool into their target primitive, so leaving out the rows of
    primitives with too few views of the other capture zeroes those primitives' sums and leaves every other sum as
    it was; the counts round-trip through evidence.pt, and asking for the filter without them is refused."""
    g0, g1, cams, pcfg, ext, ev = setup
    n0, n1 = (m.count.numel() for m in ev.models)
    views = (torch.full((n0,), 3, dtype=torch.long), torch.full((n1,), 3, dtype=torch.long))
    hit = ev.models[1].count > 0
    unseen = torch.nonzero(hit).reshape(-1)[::2]  # half of model 1's primitives with evidence: seen by no before view
    views[1][unseen] = 0
    views[1][torch.nonzero(hit).reshape(-1)[1::4]] = 1
    off = pool_evidence(ev.rays, n0, n1, PAPER, other_views=views)
    for a, b in zip(ev.models, off.models):  # min_other_views = 0: the paper's sums
        for f in dataclasses.fields(a):
            assert torch.equal(getattr(a, f.name), getattr(b, f.name)), f.name
    for k in (1, 2):
        on = pool_evidence(ev.rays, n0, n1, EvidenceConfig(min_other_views=k), other_views=views)
        for t in (0, 1):
            drop = views[t] < k
            for f in dataclasses.fields(ev.models[t]):
                x, y = getattr(ev.models[t], f.name), getattr(on.models[t], f.name)
                assert torch.equal(y[drop], torch.zeros_like(y[drop])), f.name
                assert torch.allclose(y[~drop], x[~drop]), f.name
        assert on.n_edge_rays < ev.n_edge_rays and on.n_plenoci_rays <= ev.n_plenoci_rays
        assert sum(v["edge_rays_unseen_by_other"] for v in on.per_view) == ev.n_edge_rays - on.n_edge_rays
    assert bool((views[1][unseen] < 1).all()) and float(on.models[1].count[unseen].sum()) == 0
    with pytest.raises(ValueError, match="min_other_views=1 needs"):
        pool_evidence(ev.rays, n0, n1, EvidenceConfig(min_other_views=1))
    with pytest.raises(ValueError, match="entries"):
        pool_evidence(ev.rays, n0, n1, EvidenceConfig(min_other_views=1), other_views=(views[0][:-1], views[1]))
    with pytest.raises(ValueError, match="min_other_views"):
        EvidenceConfig(min_other_views=-1)
    ev2 = pool_evidence(ev.rays, n0, n1, PAPER, other_views=views)
    save_evidence(tmp_path / "evidence.pt", ev2, g0, g1, PAPER, pcfg, ["a", "b", "c"])
    saved = load_evidence(tmp_path / "evidence.pt")
    assert all(torch.equal(s, v) for s, v in zip(saved.other_views, views))
    again = saved.pool(cfg=EvidenceConfig(min_other_views=1))
    ref = pool_evidence(ev.rays, n0, n1, EvidenceConfig(min_other_views=1), other_views=views)
    assert torch.allclose(again.models[1].delta_sum, ref.models[1].delta_sum)
    save_evidence(tmp_path / "old.pt", ev, g0, g1, PAPER, pcfg, ["a", "b", "c"])  # no counts
    with pytest.raises(ValueError, match="re-run ns-plenoci-diff"):
        load_evidence(tmp_path / "old.pt").pool(cfg=EvidenceConfig(min_other_views=1))
    # a file written before the switch existed (no key, no counts) is pooled as it was made: the paper's way
    d = torch.load(tmp_path / "old.pt", weights_only=False)
    del d["evidence_config"]["min_other_views"], d["other_views"]
    torch.save(d, tmp_path / "older.pt")
    older = load_evidence(tmp_path / "older.pt")
    assert older.evidence_config.min_other_views == 0 and older.other_views is None
    assert torch.equal(older.pool().models[1].delta_sum, ev.models[1].delta_sum)
