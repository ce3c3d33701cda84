"""A tiny procedural capture for tests and benchmarks: coloured boxes on a plane, as ground-truth Gaussians
rendered by the reference renderer (or gsplat on CUDA), written in the scene-pair capture layout.

The capture has ``transforms.json`` (nerfstudio format, explicit ``train_filenames``/``test_filenames``),
``images/``, ground-truth instance maps ``instances/`` (``instance_path``: an oracle, for scoring only) and a
noisy sparse point cloud ``sparse_pc.ply`` sampled from the surfaces (standing in for SfM points).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch

from plenoci_ns.data.scene_pair import default_split

C0 = 0.28209479177387814


@dataclass
class BoxScene:
    """Ground-truth Gaussians and their instance ids (0 = plane, 1.. = boxes)."""

    params: Dict[str, torch.Tensor]
    instance: torch.Tensor  # [N] int64


def _surface(points: np.ndarray, normal: np.ndarray, spacing: float, color, inst: int, rows: List):
    for p in points:
        rows.append((p, normal, spacing, color, inst))


def box_scene(seed: int = 0, plane_cells: int = 18, box_cells: int = 5, sh_degree: int = 1,
              plane_color: Tuple[float, float, float] = (0.7, 0.68, 0.6), face_shades=(1.0, 0.92, 0.85),
              sigma_factor: float = 0.45,
              boxes: Optional[Sequence[Tuple[Tuple[float, float], Tuple[float, float, float], Tuple[float, float, float]]]] = None
              ) -> BoxScene:
    """Flat Gaussians tiling a plane (z=0, [-1,1]^2) and the five visible faces of each box.

    Faces are shaded by orientation (``face_shades``: top, x-facing, y-facing), the plane is uniform.

    ``boxes``: ((x, y) centre, (sx, sy, sz) size, (r, g, b) colour) per box.
    """
    rng = np.random.default_rng(seed)
    if boxes is None:
        boxes = [((-0.45, -0.3), (0.45, 0.45, 0.5), (0.85, 0.15, 0.1)),
                 ((0.45, -0.2), (0.4, 0.55, 0.35), (0.1, 0.7, 0.2)),
                 ((0.0, 0.5), (0.5, 0.35, 0.6), (0.15, 0.25, 0.9))]
    rows: List = []
    sp = 2.0 / plane_cells
    g = (np.arange(plane_cells) + 0.5) * sp - 1.0
    X, Y = np.meshgrid(g, g)
    plane_pts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], -1)
    for p in plane_pts:
        rows.append((p, np.array([0, 0, 1.0]), sp, plane_color, 0))
    for k, ((cx, cy), (sx, sy, sz), col) in enumerate(boxes, start=1):
        centre = np.array([cx, cy, sz / 2])
        half = np.array([sx, sy, sz]) / 2
        for axis in range(3):
            for sign in (-1, 1):
                if axis == 2 and sign < 0:
                    continue  # bottom face hidden by the plane
                u, v = [a for a in range(3) if a != axis]
                nu = max(2, int(round(box_cells * 2 * half[u] / 0.5)))
                nv = max(2, int(round(box_cells * 2 * half[v] / 0.5)))
                gu = ((np.arange(nu) + 0.5) / nu * 2 - 1) * half[u]
                gv = ((np.arange(nv) + 0.5) / nv * 2 - 1) * half[v]
                GU, GV = np.meshgrid(gu, gv)
                pts = np.zeros((GU.size, 3))
                pts[:, u], pts[:, v] = GU.ravel(), GV.ravel()
                pts[:, axis] = sign * half[axis]
                n = np.zeros(3)
                n[axis] = sign
                shade = face_shades[0] if axis == 2 else (face_shades[1] if axis == 0 else face_shades[2])
                spacing = max(2 * half[u] / nu, 2 * half[v] / nv)
                _surface(pts + centre, n, spacing, tuple(shade * c for c in col), k, rows)
    N = len(rows)
    means = np.stack([r[0] for r in rows]).astype(np.float32)
    normals = np.stack([r[1] for r in rows])
    spacing = np.array([r[2] for r in rows])
    colors = np.array([r[3] for r in rows], dtype=np.float32)
    inst = np.array([r[4] for r in rows], dtype=np.int64)
    # flat discs: thin along the normal, ~0.7 spacing across; quaternion rotating z onto the normal
    quats = np.zeros((N, 4))
    for i, nrm in enumerate(normals):
        z = np.array([0, 0, 1.0])
        ax = np.cross(z, nrm)
        s = np.linalg.norm(ax)
        c = float(np.dot(z, nrm))
        if s < 1e-8:
            quats[i] = [1, 0, 0, 0] if c > 0 else [0, 1, 0, 0]
        else:
            ang = math.atan2(s, c)
            ax /= s
            quats[i] = [math.cos(ang / 2), *(math.sin(ang / 2) * ax)]
    scales = np.stack([sigma_factor * spacing, sigma_factor * spacing, np.full(N, 0.004)], -1)
    jitter = rng.normal(0, 0.003, size=(N, 3))
    K = (sh_degree + 1) ** 2 - 1
    params = {
        "means": torch.tensor(means + jitter, dtype=torch.float32),
        "quats": torch.tensor(quats, dtype=torch.float32),
        "scales": torch.log(torch.tensor(scales, dtype=torch.float32)),
        "opacities": torch.full((N, 1), 4.0),
        "features_dc": torch.tensor((colors - 0.5) / C0, dtype=torch.float32),
        "features_rest": torch.zeros(N, K, 3),
    }
    return BoxScene(params, torch.from_numpy(inst))


def ring_cameras(n: int, width: int, height: int, radius: float = 3.0, elevation_deg: float = 35.0,
                 fov_deg: float = 50.0, jitter_seed: int = 0, phase: float = 0.0):
    """``n`` cameras on a ring around the origin (looking at (0,0,0.15)), slightly varying elevation; ``phase``
    (radians) rotates the ring (a second capture on a different trajectory)."""
    from plenoci_ns.render import Camera

    rng = np.random.default_rng(jitter_seed)
    cams = []
    for i in range(n):
        a = 2 * math.pi * i / n + phase
        el = math.radians(elevation_deg + 8 * math.sin(3 * a) + rng.normal(0, 1.0))
        eye = (radius * math.cos(el) * math.cos(a), radius * math.cos(el) * math.sin(a), radius * math.sin(el))
        cams.append(Camera.look_at(eye, (0.0, 0.0, 0.15), (0.0, 0.0, 1.0), width=width, height=height,
                                   fov_deg=fov_deg))
    return cams


def _write_ply(path: Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    header = ("ply\nformat ascii 1.0\n"
              f"element vertex {len(xyz)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    lines = [f"{p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {c[0]} {c[1]} {c[2]}" for p, c in zip(xyz, rgb)]
    path.write_text(header + "\n".join(lines) + "\n")


@torch.no_grad()
def _render_gsplat(scene: BoxScene, cam, device: str):
    """GT view with gsplat 3DGUT (CUDA): rgb uint8 and instance map (id + 1; 0 = uncovered) by one-hot argmax."""
    from gsplat.rendering import rasterization

    p = {k: v.to(device) for k, v in scene.params.items()}
    cam = cam.to(device=device)
    common = dict(means=p["means"], quats=p["quats"], scales=torch.exp(p["scales"]),
                  opacities=torch.sigmoid(p["opacities"]).squeeze(-1), viewmats=cam.viewmat()[None].float(),
                  Ks=cam.K()[None].float(), width=cam.width, height=cam.height, packed=False, with_ut=True,
                  with_eval3d=True)
    sh = torch.cat([p["features_dc"][:, None], p["features_rest"]], 1)
    deg = int(math.isqrt(sh.shape[1])) - 1
    img, alpha, _ = rasterization(colors=sh, sh_degree=deg, **common)
    k = int(scene.instance.max()) + 1
    onehot = torch.nn.functional.one_hot(scene.instance.to(device), k + (-k) % 3).float()
    occ, _, _ = rasterization(colors=onehot, sh_degree=None, channel_chunk=3, **common)
    inst = torch.where(alpha[0, ..., 0] > 0.5, occ[0, ..., :k].argmax(-1) + 1, torch.zeros_like(alpha[0, ..., 0],
                                                                                             dtype=torch.long))
    rgb = (img[0].clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
    return rgb, inst.cpu().numpy()


@torch.no_grad()
def write_box_capture(out: Path, *, n_views: int = 20, width: int = 64, height: int = 48, seed: int = 0,
                      point_fraction: float = 0.8, point_noise: float = 0.02, plane_cells: int = 18,
                      box_cells: int = 5, device: str = "cpu", boxes=None, phase: float = 0.0,
                      radius: float = 3.0, elevation_deg: float = 35.0) -> Dict[str, object]:
    """Render the box scene into ``out`` (a capture folder). Returns {"scene", "cameras", "train", "test"}.

    ``boxes`` (see `box_scene`) changes the objects, ``phase``/``radius``/``elevation_deg`` the trajectory: two
    calls make the two captures of a scene pair."""
    import cv2

    from plenoci_ns.render import Gaussians, render

    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "instances").mkdir(parents=True, exist_ok=True)
    scene = box_scene(seed=seed, plane_cells=plane_cells, box_cells=box_cells, boxes=boxes)
    g = Gaussians(**{k: v.to(device) for k, v in scene.params.items()})
    cams = ring_cameras(n_views, width, height, radius=radius, elevation_deg=elevation_deg, jitter_seed=seed,
                        phase=phase)
    frames = []
    for i, cam in enumerate(cams):
        if str(device).startswith("cuda"):
            rgb, inst = _render_gsplat(scene, cam, device)
        else:
            r = render(g, cam.to(device=device), backend="torch")
            rgb = (r["rgb"].clamp(0, 1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
            dom = r["dominant_id"].cpu()
            inst = torch.where(dom >= 0, scene.instance[dom.clamp(min=0)] + 1, torch.zeros_like(dom)).numpy()
        name = f"{i:04d}.png"
        cv2.imwrite(str(out / "images" / name), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(out / "instances" / name), inst.astype(np.uint8))
        frames.append({"file_path": f"images/{name}", "instance_path": f"instances/{name}",
                       "transform_matrix": cam.c2w.tolist()})
    train, test = default_split([f["file_path"] for f in frames])
    rng = np.random.default_rng(seed + 1)
    N = scene.params["means"].shape[0]
    pick = np.sort(rng.choice(N, size=int(point_fraction * N), replace=False))
    xyz = scene.params["means"].numpy()[pick] + rng.normal(0, point_noise, size=(pick.size, 3))
    rgb = np.clip((scene.params["features_dc"].numpy()[pick] * C0 + 0.5) * 255, 0, 255).astype(np.uint8)
    _write_ply(out / "sparse_pc.ply", xyz, rgb)
    c = cams[0]
    meta = {"camera_model": "OPENCV", "fl_x": c.fx, "fl_y": c.fy, "cx": c.cx, "cy": c.cy, "w": c.width,
            "h": c.height, "ply_file_path": "sparse_pc.ply", "frames": frames,
            "train_filenames": train, "test_filenames": test}
    (out / "transforms.json").write_text(json.dumps(meta, indent=2))
    return {"scene": scene, "cameras": cams, "train": train, "test": test}


# ----------------------------------------------------------------------------------------------------------------
# Scene-pair fixtures (tests, benchmarks, `make demo`): the box pair and its ground truth
# ----------------------------------------------------------------------------------------------------------------

#: The demo pair: box 1 (red) moves (geometric), box 2 is repainted green -> yellow (appearance), box 3 unchanged.
BOXES_BEFORE = [((-0.45, -0.3), (0.45, 0.45, 0.5), (0.85, 0.15, 0.1)),
                ((0.45, -0.2), (0.4, 0.55, 0.35), (0.1, 0.7, 0.2)),
                ((0.0, 0.5), (0.5, 0.35, 0.6), (0.15, 0.25, 0.9))]
BOXES_AFTER = [((-0.6, 0.25), (0.45, 0.45, 0.5), (0.85, 0.15, 0.1)),
               ((0.45, -0.2), (0.4, 0.55, 0.35), (0.9, 0.8, 0.1)),
               ((0.0, 0.5), (0.5, 0.35, 0.6), (0.15, 0.25, 0.9))]


def write_ground_truth(after_dir: Path, info_before, info_after, device: str = "cpu") -> None:
    """after/change/<stem>.png from the ground-truth Gaussians: 1 moved box (both places), 2 repainted box.
    Rendered on ``device`` (the reference renderer on CPU; the CUDA kernel, checked against it, on a GPU)."""
    import cv2

    from plenoci_ns.render import Gaussians, render

    labs = []
    for info in (info_before, info_after):
        sc = info["scene"]
        labs.append((Gaussians(**sc.params).to(device),
                     torch.stack([(sc.instance == 1).float(), (sc.instance == 2).float()], -1).to(device)))
    (after_dir / "change").mkdir(exist_ok=True)
    for i, cam in enumerate(info_after["cameras"]):
        name = f"images/{i:04d}.png"
        if name not in info_after["test"]:
            continue
        soft = torch.maximum(*[render(g, cam.to(device=device), features=ch, backend="auto")["features"]
                               for g, ch in labs]).cpu()
        m = np.zeros((cam.height, cam.width), np.uint8)
        m[soft[..., 1].numpy() >= 0.5] = 2
        m[soft[..., 0].numpy() >= 0.5] = 1
        cv2.imwrite(str(after_dir / "change" / f"{i:04d}.png"), m)


def write_box_pair(root: Path, *, n_views: int = 20, width: int = 64, height: int = 48, device: str = "cpu"
                   ) -> Dict[str, Dict[str, object]]:
    """``root/before`` and ``root/after`` of the demo pair (different trajectories), with ``after/change/`` ground
    truth. Returns the two :func:`write_box_capture` results."""
    root = Path(root)
    kw = dict(n_views=n_views, width=width, height=height, device=device)
    before = write_box_capture(root / "before", boxes=BOXES_BEFORE, seed=0, **kw)
    after = write_box_capture(root / "after", boxes=BOXES_AFTER, seed=1, phase=0.13, radius=2.8,
                              elevation_deg=38.0, **kw)
    write_ground_truth(root / "after", before, after, device=device)
    return {"before": before, "after": after}


def write_reference_run(capture: Path, scene: BoxScene, output_dir: Path, feature_dim: int = 8) -> Path:
    """A plenoci-splat run folder (``config.yml``, ``plenoci_world_frame.json``, ``nerfstudio_models/step-0.ckpt``)
    whose checkpoint holds the capture's *ground-truth* Gaussians and instance ids, moved into the model frame the
    dataparser computes: what a perfect training would give, without minutes of training. For tests of everything
    around the diff (inputs, outputs, viewer); it is not a trained model and says so (``ckpt["plenoci"]["note"]``).
    Returns the path of ``config.yml``."""
    from scipy.spatial.transform import Rotation

    from plenoci_ns.splat.config import tiny_trainer_config

    capture = Path(capture).resolve()
    cfg = tiny_trainer_config(capture, Path(output_dir).resolve(), steps=1)
    cfg.set_timestamp()
    dp = cfg.pipeline.datamanager.dataparser
    dp.data = capture
    outs = dp.setup().get_dataparser_outputs(split="train")
    rec = outs.metadata["plenoci"]["world_frame"]
    T = torch.tensor(rec["transform"], dtype=torch.float64)  # [3, 4]: x_model = s * (R x + t)
    s = float(rec["scale"])
    p = {k: v.double() for k, v in scene.params.items()}
    means = s * (p["means"] @ T[:, :3].T + T[:, 3])
    q_r = Rotation.from_matrix(T[:, :3].numpy())
    q = p["quats"].numpy()
    q = (q_r * Rotation.from_quat(q[:, [1, 2, 3, 0]])).as_quat()[:, [3, 0, 1, 2]]  # wxyz
    n = means.shape[0]
    inst = scene.instance.long()
    feats = torch.nn.functional.one_hot(inst % feature_dim, feature_dim).float()
    prefix = "_model.gauss_params."
    state = {"_model.device_indicator_param": torch.empty(0), "_model.instance_ids": inst,
             prefix + "means": means.float(), prefix + "quats": torch.from_numpy(q).float(),
             prefix + "scales": (p["scales"] + math.log(s)).float(), prefix + "opacities": p["opacities"].float(),
             prefix + "features_dc": p["features_dc"].float(), prefix + "features_rest": p["features_rest"].float(),
             prefix + "instance_features": feats}
    base = cfg.get_base_dir()
    cfg.save_config()
    (base / "plenoci_world_frame.json").write_text(json.dumps(rec, indent=2))
    meta = {"world_frame": rec, "masks": {"source": "ground truth", "oracle": True, "reason": "write_reference_run"},
            "method": "plenoci-splat", "renderer": "none (not trained)", "mcmc_backend": "none",
            "scale_eps": float(cfg.pipeline.model.scale_eps), "instance_feature_dim": feature_dim,
            "num_instances": int(inst.max()) + 1, "lpips": "not constructed",
            "note": "ground-truth Gaussians written by plenoci_ns.splat.synthetic.write_reference_run (a test "
                    "fixture, not a trained model)", "n": n}
    (base / "nerfstudio_models").mkdir(parents=True, exist_ok=True)
    torch.save({"step": 0, "pipeline": state, "plenoci": meta}, base / "nerfstudio_models" / "step-000000000.ckpt")
    return base / "config.yml"
