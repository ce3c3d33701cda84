"""Analytic plenoptic derivatives (paper eq. 2, supplementary A) against finite differences and autograd, float64.

Discontinuities are excluded per pixel with the reference renderer's ``signature`` (the set of contributing
pairs, alpha clamps at 0.999 and colour clamps at 0): a pixel is kept for a finite difference only when its
signature is identical at -h, 0 and +h, i.e. no pair crossed the 1/255 threshold, the early stop at T <= 1e-4
did not move and no clamp switched. L is smooth in the ray there, so central differences converge at O(h^2).
"""

from __future__ import annotations

import math

import pytest
import torch

from plenoci_ns.render import render, rotation_about
from plenoci_ns.render.reference import render_torch
from scenes import orbit_camera, random_scene

H_ORIGIN = 1e-6
H_ANGLE = 1e-6


def _scene(seed, deg=3):
    g = random_scene(250, sh_degree=deg, seed=seed, opacity_range=(-1.0, 8.0))  # some alphas hit the 0.999 clamp
    return g


BG = torch.tensor([0.2, 0.5, 0.9], dtype=torch.float64)


def _kept(sigs):
    ref = sigs[0]
    ok = torch.ones(ref.shape[:2], dtype=torch.bool)
    for s in sigs[1:]:
        ok &= (s == ref).all(-1)
    return ok


def _rel_err(fd, an, mask):
    d = (fd - an)[mask]
    a = an[mask]
    return float(d.norm() / a.norm().clamp_min(1e-30)), float(((fd - an).abs() / (an.abs() + 1e-3 * an.abs().max()))[mask].max())


@pytest.mark.parametrize("seed", [0, 1])
def test_origin_derivatives_match_finite_differences(seed):
    g = _scene(seed)
    cam = orbit_camera(0.3 + seed, width=32, height_px=24)
    base = render_torch(g, cam, derivatives=True, background=BG, signature=True)
    dL = base["dL"]
    kept_total = 0
    for k in range(3):
        e = torch.zeros(3, dtype=torch.float64)
        e[k] = H_ORIGIN
        p = render_torch(g, cam.translated(e), background=BG, signature=True)
        m = render_torch(g, cam.translated(-e), background=BG, signature=True)
        fd = (p["rgb"] - m["rgb"]) / (2 * H_ORIGIN)
        mask = _kept([base["signature"], p["signature"], m["signature"]])
        mask &= base["alpha"][..., 0] > 0
        kept_total += int(mask.sum())
        rel, worst = _rel_err(fd, dL[..., k], mask)
        assert rel <= 1e-4, (k, rel)
        assert worst <= 1e-4, (k, worst)
    assert kept_total >= 0.8 * 3 * cam.width * cam.height  # the exclusion removes few pixels


@pytest.mark.parametrize("seed", [0, 1])
def test_direction_derivatives_match_camera_rotations(seed):
    """Rotating the camera by angle t about axis w turns pixel ray d into R(t) d, so dL/dt = grad_d L . (w x d)
    = L_u (u . (w x d)) + L_v (v . (w x d)) with the analytic L_u, L_v. Two axes: the camera's x and y."""
    g = _scene(seed + 10)
    cam = orbit_camera(1.0 + seed, width=32, height_px=24)
    base = render_torch(g, cam, derivatives=True, background=BG, signature=True)
    dL, basis = base["dL"], base["tangent_basis"]
    dirs = cam.ray_directions()
    for axis in (cam.c2w[:3, 0], cam.c2w[:3, 1]):
        w = axis / axis.norm()
        p = render_torch(g, cam.rotated(rotation_about(w, H_ANGLE)), background=BG, signature=True)
        m = render_torch(g, cam.rotated(rotation_about(w, -H_ANGLE)), background=BG, signature=True)
        fd = (p["rgb"] - m["rgb"]) / (2 * H_ANGLE)
        t = torch.linalg.cross(w.expand_as(dirs), dirs, dim=-1)  # w x d
        cu = (basis[..., 0, :] * t).sum(-1, keepdim=True)
        cv = (basis[..., 1, :] * t).sum(-1, keepdim=True)
        an = dL[..., 3] * cu + dL[..., 4] * cv
        mask = _kept([base["signature"], p["signature"], m["signature"]]) & (base["alpha"][..., 0] > 0)
        assert mask.float().mean() > 0.8
        rel, worst = _rel_err(fd, an, mask)
        assert rel <= 1e-4, rel
        assert worst <= 1e-4, worst


def test_exclusion_catches_discontinuities():
    """The signature must change where a pair crosses 1/255 (else the FD tests could pass by luck)."""
    g = _scene(3)
    cam = orbit_camera(0.2, width=32, height_px=24)
    a = render_torch(g, cam, signature=True)["signature"]
    b = render_torch(g, cam.translated(torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)), signature=True)["signature"]
    assert (a != b).any(-1).float().mean() > 0.05


@pytest.mark.parametrize("deg", [0, 3])
def test_analytic_matches_autograd(deg):
    g = _scene(5, deg=deg)
    cam = orbit_camera(2.0, width=24, height_px=20)
    an = render_torch(g, cam, derivatives=True, background=BG)
    dirs = cam.ray_directions().clone().requires_grad_(True)
    origins = cam.origin.expand(cam.height, cam.width, 3).clone().requires_grad_(True)
    out = render_torch(g, cam, background=BG, dirs_override=dirs, origins_override=origins)
    assert torch.allclose(out["rgb"], an["rgb"], atol=1e-12)
    basis = an["tangent_basis"]
    for c in range(3):
        go, gd = torch.autograd.grad(out["rgb"][..., c].sum(), [origins, dirs], retain_graph=True)
        ref = torch.cat([go, (gd[..., None, :] * basis).sum(-1)], -1)  # [H,W,5]
        err = (ref - an["dL"][..., c, :]).abs().max()
        scale = an["dL"].abs().max()
        assert float(err / scale) <= 1e-6, (c, float(err), float(scale))


def test_angular_basis_is_j_ang():
    """The azimuth/elevation option gives J_ang's columns about world z."""
    g = _scene(7, deg=1)
    cam = orbit_camera(0.5, width=16, height_px=12)
    out = render(g, cam, derivatives=True, tangent="angular", backend="torch")
    d = cam.ray_directions()
    phi = torch.atan2(d[..., 1], d[..., 0])
    th = torch.asin(d[..., 2])
    d_phi = torch.stack([-torch.sin(phi) * torch.cos(th), torch.cos(phi) * torch.cos(th), 0 * th], -1)
    assert torch.allclose(out["tangent_basis"][..., 0, :], d_phi, atol=1e-12)
    # L_phi by finite differences of the direction in (phi, theta)
    h = 1e-6

    def dir_of(ph, t):
        return torch.stack([torch.cos(t) * torch.cos(ph), torch.cos(t) * torch.sin(ph), torch.sin(t)], -1)

    p = render_torch(g, cam, dirs_override=dir_of(phi + h, th))["rgb"]
    m = render_torch(g, cam, dirs_override=dir_of(phi - h, th))["rgb"]
    fd = (p - m) / (2 * h)
    rel = (fd - out["dL"][..., 3]).norm() / out["dL"][..., 3].norm()
    assert float(rel) < 1e-4


def test_camera_basis_is_orthonormal_and_tangent():
    cam = orbit_camera(0.7, width=20, height_px=10)
    g = _scene(8, deg=0)
    out = render(g, cam, derivatives=True, backend="torch")
    B = out["tangent_basis"]
    d = cam.ray_directions()
    assert torch.allclose((B * d[..., None, :]).sum(-1), torch.zeros(10, 20, 2, dtype=torch.float64), atol=1e-12)
    gram = B @ B.transpose(-1, -2)
    assert torch.allclose(gram, torch.eye(2, dtype=torch.float64).expand_as(gram), atol=1e-12)
    assert math.isclose(float((B[..., 0, :] * cam.c2w[:3, 0]).sum(-1).min()), 1.0, abs_tol=0.2)
