"""culling="gsplat" (gsplat 1.5.3's 3DGUT culling, reproduced from its sources) against the exact culling."""

import torch

import scenes as S
from plenoci_ns.render import Camera, Gaussians, render
from plenoci_ns.render.intersect import gsplat_ut_tiles, prepare_view


def _one(center, scale, dtype=torch.float64):
    return Gaussians(torch.tensor([center], dtype=dtype), torch.tensor([[1.0, 0, 0, 0]], dtype=dtype),
                     torch.log(torch.tensor([[scale, scale, scale]], dtype=dtype)), torch.tensor([[4.0]], dtype=dtype),
                     torch.tensor([[1.0, 1.0, 1.0]], dtype=dtype), torch.zeros(1, 0, 3, dtype=dtype))


def _cam():
    return Camera.look_at((0.0, -3.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0), width=64, height=48, fov_deg=60.0,
                          dtype=torch.float64)


def test_gaussian_centred_outside_the_ut_margin_is_dropped_like_gsplat():
    cam = _cam()
    # image half-width at depth 3 is 3 tan(30 deg) = 1.73; x = 2.2 projects ~13 % of the width outside the image
    g = _one((2.2, 0.0, 0.0), 0.35)
    exact = render(g, cam, backend="torch")
    gs = render(g, cam, backend="torch", culling="gsplat")
    assert float(exact["alpha"][:, -1].max()) > 0.05  # its footprint reaches the right border
    assert float(gs["alpha"].max()) == 0.0  # gsplat's UT validity check drops it
    _, _, _, _, keep = gsplat_ut_tiles(prepare_view(g, cam), cam)
    assert not bool(keep[0])


def test_gaussians_inside_the_image_render_the_same():
    cam = _cam()
    g = _one((0.3, 0.0, 0.2), 0.1)
    a = render(g, cam, backend="torch")
    b = render(g, cam, backend="torch", culling="gsplat")
    assert float((a["rgb"] - b["rgb"]).abs().max()) < 1e-3
    _, _, _, _, keep = gsplat_ut_tiles(prepare_view(g, cam), cam)
    assert bool(keep[0])


def test_random_scene_differences_are_confined_to_culled_pairs():
    g = S.random_scene(800, sh_degree=1, seed=3, dtype=torch.float64, scale_range=(-4.0, -2.5),
                       opacity_range=(0.0, 4.0), extent=0.5)
    cam = S.orbit_camera(0.4, width=48, height_px=36)
    a = render(g, cam, backend="torch")
    b = render(g, cam, backend="torch", culling="gsplat")
    # a compact scene well inside the view: gsplat's tile boxes lose at most a few pairs near alpha = 1/255
    assert float((a["rgb"] - b["rgb"]).abs().max()) < 2e-2
    assert float((a["alpha"] - b["alpha"]).abs().mean()) < 1e-4


def test_reference_consumes_lists_given_by_gaussian_id():
    """render_torch(lists=...) (the mode that takes gsplat's CUDA lists) reproduces its own culling's render when
    handed the same lists over original Gaussian indices, and refuses lists naming Gaussians it culled."""
    import pytest

    from plenoci_ns.render.intersect import TileLists, tile_lists
    from plenoci_ns.render.reference import render_torch

    g = S.random_scene(400, seed=3, dtype=torch.float64)
    g.means[0] = torch.tensor([3.0 * torch.cos(torch.tensor(0.5)), 3.0 * torch.sin(torch.tensor(0.5)), 0.8]) * 1.5
    cam = S.orbit_camera(0.5, width=40, height_px=30)
    prep = prepare_view(g, cam, with_color_grad=True)
    lists = tile_lists(prep, cam, culling="gsplat")
    by_id = TileLists(lists.tile_offsets, prep.ids[lists.flatten_ids], lists.tiles_x, lists.tiles_y)
    ref = render_torch(g, cam, culling="gsplat", derivatives=True)
    out = render_torch(g, cam, lists=by_id, derivatives=True)
    for k in ("rgb", "alpha", "depth", "dL", "dominant_id", "n_contrib"):
        assert torch.equal(out[k], ref[k]), k
    culled = sorted(set(range(len(g))) - set(prep.ids.tolist()))
    assert 0 in culled  # behind the camera
    bad = TileLists(by_id.tile_offsets, by_id.flatten_ids.clone(), by_id.tiles_x, by_id.tiles_y)
    bad.flatten_ids[0] = culled[0]
    with pytest.raises(ValueError, match="culled"):
        render_torch(g, cam, lists=bad)
