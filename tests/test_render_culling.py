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
