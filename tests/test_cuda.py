"""GPU tests (skipped without CUDA): the CUDA kernel against the reference, the reference against gsplat 3DGUT.

Run on the GPU machine with ``bash tools/device_gpu_tests.sh`` (see README).
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

import scenes as S
from plenoci_ns.plenoptic import default_config, plenoci
from plenoci_ns.render import render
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
    a = plenoci(g, cam, dataclasses.replace(default_config(), backend="cuda"))
    b = plenoci(g, cam, dataclasses.replace(default_config(), backend="torch"))
    scale = float(b["eigenvalues"].abs().max())
    err = float((a["eigenvalues"] - b["eigenvalues"]).abs().max()) / scale
    agree = float((a["mask"] == b["mask"]).float().mean())
    print(f"plenoci eigenvalues cuda vs torch: max abs err / max = {err:.2e}; masks agree on {100 * agree:.3f}%")
    # float32 conditioning: the torch backend in float32 vs float64 on this scene differs by 2.3e-3 of the maximum
    # (measured on CPU, 2026-12-14); the kernel (float32) is held to the same order
    assert err <= 1e-2
    assert agree >= 0.999
