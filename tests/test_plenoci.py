"""The PlenoCI feature on synthetic scenes built here (paper sec. 3.2), with the global preset configs/plenoci.yaml."""

from __future__ import annotations

import dataclasses

import torch
import torch.nn.functional as F

import scenes as S
from plenoci_ns.plenoptic import PlenoCIConfig, default_config, plenoci
from plenoci_ns.render import rotation_about


def _cfg(**kw) -> PlenoCIConfig:
    return dataclasses.replace(default_config(), backend="torch", **kw)


def test_preset_loads_and_is_the_documented_one():
    cfg = default_config()
    assert cfg.array_size == 3 and cfg.tau2 > 0 and cfg.temperature > 0


def test_outputs_shapes_and_order():
    cam = S.plenoci_camera(32, 24, dtype=torch.float32)
    out = plenoci(S.occlusion_scene(torch.float32), cam, _cfg())
    assert out["eigenvalues"].shape == (24, 32, 5)
    ev = out["eigenvalues"]
    assert (ev[..., :-1] >= ev[..., 1:] - 1e-6).all()
    assert out["lambda2"].shape == (24, 32) and out["mask"].dtype == torch.bool and out["edges"].dtype == torch.bool
    assert torch.equal(out["mask"], (out["lambda2"] >= _cfg().tau2) & out["edges"])
    assert ((out["e"] > 0.5) == (out["lambda2"] > _cfg().tau2)).all()


def test_lambertian_texture_edges_stay_below_tau2():
    cfg = _cfg()
    out = plenoci(S.lambertian_plane_scene(torch.float32), S.plenoci_camera(dtype=torch.float32), cfg)
    edges = out["edges"]
    assert edges.sum() > 200  # the checker gives plenty of Canny edges
    assert float(out["eigenvalues"][..., 0][edges].median()) > 100 * cfg.tau2  # strong texture gradients ...
    assert float(out["lambda2"][edges].max()) < cfg.tau2  # ... but rank <= 2: no PlenoCI
    assert not out["mask"].any()


def _boundary(mask: torch.Tensor) -> torch.Tensor:
    f = mask.float()[None, None]
    dil = F.max_pool2d(f, 3, 1, 1)[0, 0] > 0
    ero = -F.max_pool2d(-f, 3, 1, 1)[0, 0] > 0
    return dil & ~ero


def test_occluding_edge_exceeds_tau2():
    cfg = _cfg()
    g = S.occlusion_scene(torch.float32)
    n_back = 90 * 90
    out = plenoci(g, S.plenoci_camera(dtype=torch.float32), cfg)
    front = out["dominant_id"] >= n_back
    occl = _boundary(front) & out["edges"]
    assert occl.sum() > 40
    frac = float((out["lambda2"][occl] >= cfg.tau2).float().mean())
    assert frac >= 0.75, frac
    assert out["mask"][occl].float().mean() >= 0.75
    # texture edges of the back plane away from the occluder stay below
    far = out["edges"] & ~(F.max_pool2d(front.float()[None, None], 9, 1, 4)[0, 0] > 0)
    assert far.sum() > 50
    assert float(out["lambda2"][far].max()) < cfg.tau2


def test_specular_highlight_exceeds_tau2_and_lambertian_twin_does_not():
    cfg = _cfg()
    cam = S.plenoci_camera(dtype=torch.float32)
    spec = plenoci(S.specular_scene(torch.float32, strength=2.0), cam, cfg)
    lamb = plenoci(S.specular_scene(torch.float32, strength=0.0), cam, cfg)
    assert float((spec["lambda2"] >= cfg.tau2).float().mean()) > 0.1
    assert spec["mask"].sum() > 10
    assert float(lamb["lambda2"].max()) < 0.1 * cfg.tau2


def test_world_rotation_leaves_eigenvalues_unchanged():
    """Rotate Gaussians (means and orientations) and camera by one random rotation: eigenvalues agree to 1e-4.
    SH degree 0, whose colours do not depend on the world's orientation."""
    torch.manual_seed(0)
    g = S.random_scene(300, sh_degree=0, seed=4, dtype=torch.float64)
    cam = S.orbit_camera(0.4, width=40, height_px=30, dtype=torch.float64)
    R = rotation_about(torch.randn(3, dtype=torch.float64), 1.234)
    # quaternion of R (wxyz), then q_R * q
    w = torch.sqrt(1 + R.trace()) / 2
    qR = torch.stack([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])
    q = g.quats
    a1, b1, c1, d1 = qR
    a2, b2, c2, d2 = q.unbind(-1)
    qn = torch.stack([a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2, a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2,
                      a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2, a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2], -1)
    g2 = dataclasses.replace(g, means=g.means @ R.T, quats=qn)
    c2w = cam.c2w.clone()
    c2w[:3, :3] = R @ c2w[:3, :3]
    c2w[:3, 3] = R @ c2w[:3, 3]
    cam2 = dataclasses.replace(cam, c2w=c2w)
    cfg = _cfg()
    a = plenoci(g, cam, cfg)["eigenvalues"]
    b = plenoci(g2, cam2, cfg)["eigenvalues"]
    scale = a.abs().max()
    assert scale > 1.0
    rel = (a - b).abs() / (a.abs() + 1e-6 * scale)
    assert float(rel.max()) <= 1e-4, float(rel.max())
