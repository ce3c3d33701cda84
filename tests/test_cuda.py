"""GPU tests (skipped without CUDA): the CUDA kernel against the reference, the reference against gsplat 3DGUT.

Run on the GPU machine with ``bash tools/device_gpu_tests.sh`` (see README).
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

import scenes as S
from plenoci_ns.plenoptic import default_config, plenoci
from plenoci_ns.render import Gaussians, render
from plenoci_ns.render.reference import render_torch

pytestmark = pytest.mark.gpu
DEV = "cuda"


def _scene(seed, n=3000, deg=3, feats=0):
    return S.random_scene(n, sh_degree=deg, seed=seed, dtype=torch.float32, scale_range=(-4.0, -2.0),
                          opacity_range=(-2.0, 5.0), with_features=feats).to(DEV)


def _cam(seed, w=160, h=120):
    return S.orbit_camera(0.7 * seed, width=w, height_px=h, dtype=torch.float32).to(DEV)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cuda_matches_reference(seed):
    g = _scene(seed)
    cam = _cam(seed)
    bg = torch.tensor([0.1, 0.2, 0.3], device=DEV)
    cu = render(g, cam, derivatives=True, backend="cuda", background=bg)
    ref = render_torch(g.to(dtype=torch.float64), cam.to(dtype=torch.float64), derivatives=True, background=bg)
    # A pair at the edge of the early stop (T (1 - alpha) <= 1e-4) can be in one set and not the other (float32 vs
    # float64 transmittance); such a pixel differs by up to ~1e-4 x colour. Compare where both evaluated the same
    # number of contributing Gaussians, and require that to be nearly every pixel.
    same_set = cu["n_contrib"] == ref["n_contrib"]
    frac = float(same_set.double().mean())
    print(f"seed {seed} identical contributor counts on {100 * frac:.3f}% of pixels")
    assert frac >= 0.999
    for k in ("rgb", "alpha", "depth"):
        err = float((cu[k].double() - ref[k]).abs()[same_set].max())
        print(f"seed {seed} {k} max abs err {err:.2e}")
        assert err <= 1e-4, (k, err)
    rel = float((cu["dL"].double() - ref["dL"])[same_set].norm() / ref["dL"][same_set].norm())
    print(f"seed {seed} dL relative err {rel:.2e}")
    assert rel <= 1e-3
    same = float((cu["dominant_id"] == ref["dominant_id"]).double().mean())
    print(f"seed {seed} dominant ids identical on {100 * same:.3f}% of pixels")
    assert same >= 0.999
    assert torch.allclose(cu["tangent_basis"].double(), ref["tangent_basis"], atol=1e-6)


def test_cuda_features_match_reference():
    g = _scene(5, n=2000, feats=21)  # 21 channels: one 16-wide launch plus one 8-wide
    cam = _cam(5, 96, 72)
    cu = render(g, cam, features=True, backend="cuda")
    ref = render_torch(g, cam, features=g.features)
    err = float((cu["features"] - ref["features"]).abs().max())
    print(f"features max abs err {err:.2e}")
    assert cu["features"].shape == (72, 96, 21)
    assert err <= 1e-4


def test_auto_backend_uses_cuda_and_agrees():
    g = _scene(6, n=1000)
    cam = _cam(6, 64, 48)
    a = render(g, cam, backend="auto")
    b = render(g, cam, backend="cuda")
    assert torch.equal(a["rgb"], b["rgb"])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reference_matches_gsplat_3dgut(seed):
    from plenoci_ns.compat import require_gsplat

    gsplat = require_gsplat()
    g = _scene(seed + 20)
    cam = _cam(seed + 20)
    bg = torch.tensor([0.3, 0.1, 0.2], device=DEV)
    # gsplat culls with its UT projection (a Gaussian with a sigma point more than 10 % outside the image is dropped)
    # and lists Gaussians per tile from the UT 2D covariance: culling="gsplat" reproduces both
    ref = render_torch(g, cam, background=bg, culling="gsplat")
    exact = render_torch(g, cam, background=bg)
    q = g.quats / g.quats.norm(dim=-1, keepdim=True)
    colors, alphas, _ = gsplat.rasterization(
        g.means, q, torch.exp(g.scales), torch.sigmoid(g.opacities.reshape(-1)), g.shs(),
        cam.viewmat()[None], cam.K()[None], cam.width, cam.height, sh_degree=g.sh_degree, near_plane=0.01,
        backgrounds=bg[None], packed=False, with_ut=True, with_eval3d=True)
    d = (colors[0] - ref["rgb"]).abs().amax(-1)
    err = float(d.max())
    aerr = float((alphas[0] - ref["alpha"]).abs().max())
    bad = (d > 1e-3).nonzero()
    print(f"seed {seed} gsplat 3DGUT vs reference (culling=gsplat): rgb max abs {err:.2e} (mean {float(d.mean()):.2e}, "
          f"{bad.shape[0]} of {d.numel()} pixels > 1e-3, first at {bad[:5].tolist()}), alpha max abs {aerr:.2e}; "
          f"vs exact culling: rgb max abs {float((colors[0] - exact['rgb']).abs().max()):.2e}, "
          f"contributors (gsplat culling) mean {float(ref['n_contrib'].float().mean()):.1f}")
    assert err <= 1e-3
    assert aerr <= 1e-3


def test_plenoci_cuda_matches_torch():
    cam = S.plenoci_camera(dtype=torch.float32).to(DEV)
    g = S.occlusion_scene(torch.float32).to(DEV)
    # exact culling on both sides: the same pairs (the torch backend's "gsplat" culling is an emulation)
    a = plenoci(g, cam, dataclasses.replace(default_config(), backend="cuda", culling="exact"))
    b = plenoci(g, cam, dataclasses.replace(default_config(), backend="torch", culling="exact"))
    scale = float(b["eigenvalues"].abs().max())
    err = float((a["eigenvalues"] - b["eigenvalues"]).abs().max()) / scale
    agree = float((a["mask"] == b["mask"]).float().mean())
    print(f"plenoci eigenvalues cuda vs torch: max abs err / max = {err:.2e}; masks agree on {100 * agree:.3f}%")
    # float32 conditioning: the torch backend in float32 vs float64 on this scene differs by 2.3e-3 of the maximum
    # (measured on CPU, 2026-12-14); the kernel (float32) is held to the same order
    assert err <= 1e-2
    assert agree >= 0.999


def _hard_scene(seed, n=4000):
    """Random Gaussians plus some just in front of the camera (depth 0.05-0.6, large) and some whose centres project
    near or beyond the image border: where culling and tile boxes matter."""
    cam = _cam(seed, 160, 120)
    g = _scene(seed, n=n)
    gen = torch.Generator().manual_seed(100 + seed)
    o = cam.origin.cpu()
    R = cam.rotation_cv().cpu()
    m = 300
    # near the camera: inside the view frustum at small depth
    z = torch.rand(m, generator=gen) * 0.55 + 0.05
    xy = (torch.rand(m, 2, generator=gen) * 2 - 1) * 0.5 * z[:, None]
    near = o + torch.cat([xy, z[:, None]], -1) @ R.T
    # near the border: centres projecting within +-12 % of the image edges, at depth 2-3.5
    zb = torch.rand(m, generator=gen) * 1.5 + 2.0
    u = torch.where(torch.rand(m, generator=gen) < 0.5, torch.rand(m, generator=gen) * 0.24 - 0.12,
                    1 + torch.rand(m, generator=gen) * 0.24 - 0.12) * cam.width
    v = torch.rand(m, generator=gen) * cam.height
    swap = torch.rand(m, generator=gen) < 0.5
    u, v = torch.where(swap, v / cam.height * cam.width, u), torch.where(swap, u / cam.width * cam.height, v)
    xb = (u - cam.cx) / cam.fx * zb
    yb = (v - cam.cy) / cam.fy * zb
    border = o + torch.stack([xb, yb, zb], -1) @ R.T
    extra = torch.cat([near, border]).to(DEV)
    k = extra.shape[0]
    scales = torch.cat([torch.rand(m, generator=gen) * 1.5 - 4.0, torch.rand(m, generator=gen) * 1.5 - 3.5])
    add = Gaussians(means=extra, quats=torch.randn(k, 4, generator=gen).to(DEV),
                    scales=(scales[:, None] + 0.3 * torch.randn(k, 3, generator=gen)).to(DEV),
                    opacities=(torch.rand(k, 1, generator=gen) * 6 - 1).to(DEV),
                    features_dc=(torch.randn(k, 3, generator=gen) * 0.8).to(DEV),
                    features_rest=(torch.randn(k, 15, 3, generator=gen) * 0.3).to(DEV))
    cat = lambda a, b: torch.cat([a, b])  # noqa: E731
    return Gaussians(means=cat(g.means, add.means), quats=cat(g.quats, add.quats), scales=cat(g.scales, add.scales),
                     opacities=cat(g.opacities, add.opacities), features_dc=cat(g.features_dc, add.features_dc),
                     features_rest=cat(g.features_rest, add.features_rest)), cam


def _gsplat_render(g, cam, bg):
    from plenoci_ns.compat import require_gsplat

    gsplat = require_gsplat()
    q = g.quats / g.quats.norm(dim=-1, keepdim=True)
    colors, alphas, _ = gsplat.rasterization(
        g.means, q, torch.exp(g.scales), torch.sigmoid(g.opacities.reshape(-1)), g.shs(),
        cam.viewmat()[None], cam.K()[None], cam.width, cam.height, sh_degree=g.sh_degree, near_plane=0.01,
        backgrounds=bg[None], packed=False, with_ut=True, with_eval3d=True)
    return colors[0], alphas[0]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cuda_gsplat_culling_matches_gsplat_3dgut(seed):
    """Our kernel on gsplat's own pre-pass reproduces gsplat's 3DGUT render, with Gaussians at the border and next to
    the camera."""
    g, cam = _hard_scene(seed)
    bg = torch.tensor([0.3, 0.1, 0.2], device=DEV)
    ours = render(g, cam, background=bg, backend="cuda", culling="gsplat")
    ours_d = render(g, cam, background=bg, backend="cuda", culling="gsplat", derivatives=True)
    col, alp = _gsplat_render(g, cam, bg)
    err = float((ours["rgb"] - col).abs().max())
    aerr = float((ours["alpha"] - alp).abs().max())
    derr = float((ours_d["rgb"] - col).abs().max())
    print(f"seed {seed} ours (culling=gsplat, CUDA pre-pass) vs gsplat 3DGUT: rgb max abs {err:.2e}, alpha {aerr:.2e}, "
          f"rgb with derivatives {derr:.2e}; mean contributors {float(ours['n_contrib'].float().mean()):.1f}")
    assert err <= 1e-3 and aerr <= 1e-3 and derr <= 1e-3


@pytest.mark.parametrize("seed", [0, 1])
def test_cuda_on_gsplat_lists_matches_reference_on_the_same_lists(seed):
    """Kernel vs float64 reference, both consuming gsplat's lists (the reference's lists= mode), pair for pair."""
    from plenoci_ns.render.cuda import prepare_views

    g, cam = _hard_scene(seed + 10, n=2500)
    bg = torch.tensor([0.1, 0.2, 0.3], device=DEV)
    pv = prepare_views(g, [cam], derivatives=True, culling="gsplat")
    cu = render(g, cam, derivatives=True, backend="cuda", background=bg, culling="gsplat")
    ref = render_torch(g.to(dtype=torch.float64), cam.to(dtype=torch.float64), derivatives=True, background=bg,
                       lists=pv.lists_for(0))
    same_set = cu["n_contrib"] == ref["n_contrib"]
    frac = float(same_set.double().mean())
    errs = {k: float((cu[k].double() - ref[k]).abs()[same_set].max()) for k in ("rgb", "alpha", "depth")}
    rel = float((cu["dL"].double() - ref["dL"])[same_set].norm() / ref["dL"][same_set].norm())
    same = float((cu["dominant_id"] == ref["dominant_id"]).double().mean())
    print(f"seed {seed} gsplat lists: identical contributor counts {100 * frac:.3f}%, {errs}, dL rel {rel:.2e}, "
          f"dominant ids {100 * same:.3f}%")
    assert frac >= 0.999
    assert all(v <= 1e-4 for v in errs.values()), errs
    assert rel <= 1e-3
    assert same >= 0.999


def test_batched_cameras_equal_single_renders():
    from plenoci_ns.render.cuda import render_cuda_batch

    g = _scene(7)
    cams = [_cam(7 + 0.3 * k) for k in range(3)]
    for culling in ("gsplat", "exact"):
        batch = render_cuda_batch(g, cams, derivatives=True, culling=culling)
        for k, c in enumerate(cams):
            one = render(g, c, derivatives=True, backend="cuda", culling=culling)
            for key in ("rgb", "alpha", "depth", "dL", "dominant_id", "n_contrib", "tangent_basis"):
                assert torch.allclose(batch[key][k].double(), one[key].double(), atol=1e-6, rtol=0), (culling, key)


def test_sh_kernel_matches_torch_colours_and_origin_derivative():
    from plenoci_ns.render.cuda import sh_colors_cuda
    from plenoci_ns.render.sh import sh_colors

    g = _scene(8, n=5000)
    origins = torch.randn(4, 3, device=DEV) * 3
    for deg in range(4):
        col, dc = sh_colors_cuda(g.means, g.shs(), origins, deg, with_grad=True)
        for c in range(4):
            rc, rdc = sh_colors(g.shs().double(), (g.means - origins[c]).double(), deg, with_grad=True)
            assert float((col[c] - rc).abs().max()) <= 1e-5, deg
            assert float((dc[c] - rdc).abs().max()) <= 1e-4 * max(1.0, float(rdc.abs().max())), deg


def test_cuda_eigenvalues_match_float64_and_torch_jacobi():
    from plenoci_ns.plenoptic.eig import eigvalsh5_jacobi
    from plenoci_ns.render.cuda import eigvalsh5_cuda

    gen = torch.Generator().manual_seed(0)
    X = torch.randn(200_000, 5, 7, generator=gen, dtype=torch.float64)
    M = X @ X.transpose(-1, -2)
    ref = torch.linalg.eigvalsh(M).flip(-1).clamp_min(0)
    cu = eigvalsh5_cuda(M.float().to(DEV)).double().cpu()
    tj = eigvalsh5_jacobi(M.float().to(DEV)).double().cpu()
    scale = M.abs().amax((-1, -2))[:, None]
    e_cu = float(((cu - ref).abs() / scale).max())
    e_tj = float(((tj - ref).abs() / scale).max())
    print(f"eigenvalues: CUDA Jacobi vs float64 {e_cu:.2e}, torch Jacobi on GPU vs float64 {e_tj:.2e} (of max|a|)")
    assert e_cu <= 2e-5 and e_tj <= 2e-5


def test_structure_tensor_kernels_match_pytorch():
    """Channels-last blur and fused outer products (CUDA) vs the PyTorch path (the same functions on CPU tensors)."""
    from plenoci_ns.plenoptic.plenoci import array_offsets, blur_pixels, structure_tensor

    gen = torch.Generator().manual_seed(3)
    for shape, sigma in (((2, 50, 70, 15), 1.0), ((1, 37, 41, 25), 1.5), ((3, 4, 5, 2), 1.5)):  # last: replicate
        x = torch.randn(*shape, generator=gen)
        a = blur_pixels(x.to(DEV), sigma).cpu()
        b = blur_pixels(x, sigma)
        assert float((a - b).abs().max()) <= 1e-5 * float(b.abs().max()), shape
    dLs = torch.randn(9, 40, 56, 3, 5, generator=gen)
    cfg = default_config()
    a = structure_tensor(dLs.to(DEV), array_offsets(3), cfg).cpu()
    b = structure_tensor(dLs, array_offsets(3), cfg)
    err = float((a - b).abs().max()) / float(b.abs().max())
    print(f"structure tensor CUDA vs PyTorch: max abs / max {err:.2e}")
    assert err <= 1e-5


def test_mask_votes_and_clustering_on_cuda_match_the_torch_backend():
    """The trainer's path on a GPU: `mask_votes` with backend auto (CUDA) gives the torch backend's dominant
    primitives, and `cluster_instances` with those votes gives the same ids."""
    import numpy as np

    from plenoci_ns.splat.instance import InstanceClusteringConfig, cluster_instances, mask_votes

    g = _scene(7, n=2000, feats=8)
    views = []
    for s in range(4):
        cam = _cam(s, 64, 48)
        views.append((cam, (torch.arange(48 * 64, device=DEV).reshape(48, 64) // 700 + s) % 4))
    cu = mask_votes(g, views, backend="auto", culling="exact")
    ref = mask_votes(g, views, backend="torch", culling="exact")
    same = np.mean(np.concatenate([a.dominant == b.dominant for a, b in zip(cu, ref)]))
    print(f"mask votes: dominant ids identical on {100 * same:.3f}% of pixels")
    assert same >= 0.999
    cfg = InstanceClusteringConfig()
    ids_cu = cluster_instances(g.means, g.features, g.opacity(), cfg, votes=cu)
    ids_ref = cluster_instances(g.means, g.features, g.opacity(), cfg, votes=ref)
    agree = float((ids_cu == ids_ref).double().mean())
    print(f"cluster ids from CUDA votes equal to the torch backend's on {100 * agree:.2f}% of Gaussians")
    assert agree >= 0.99
