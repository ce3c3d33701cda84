"""COLMAP model -> scene-pair layout helpers shared by registration and the importers (pycolmap 4.x).

- :func:`c2w_opengl`: COLMAP ``cam_from_world`` (OpenCV axes) -> camera-to-world, OpenGL axes (nerfstudio).
- :class:`Undistorter`: remaps images (bilinear) and label masks (nearest) of any COLMAP camera model to a pinhole
  camera with the same focal lengths, principal point and size. Pixels that fall outside the source are black in
  images and ``fill`` (e.g. 255 = ignore) in masks.
- :func:`write_ply`: a binary PLY of coloured points (opens in MeshLab / CloudCompare / Open3D / nerfstudio).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from plenoci_ns.data.scene_pair import ScenePairError, default_split, make_transforms, write_change_mask, write_transforms

PINHOLE_MODELS = ("SIMPLE_PINHOLE", "PINHOLE")
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def model_name(camera) -> str:
    m = camera.model
    return m.name if hasattr(m, "name") else str(m).split(".")[-1]


def c2w_opengl(image) -> np.ndarray:
    """Camera-to-world (OpenGL axes: +X right, +Y up, camera looks along -Z) of a registered pycolmap Image."""
    cfw = image.cam_from_world()
    cfw = cfw() if callable(cfw) else cfw
    w2c = np.eye(4)
    w2c[:3, :4] = np.asarray(cfw.matrix())
    return np.linalg.inv(w2c) @ _CV_TO_GL


def pinhole_intrinsics(camera) -> dict:
    """fl_x, fl_y, cx, cy, w, h of a camera (the undistorted pinhole keeps the model's focal lengths and centre)."""
    fi = list(camera.focal_length_idxs())
    p = np.asarray(camera.params, dtype=np.float64)
    fx = float(p[fi[0]])
    fy = float(p[fi[1]]) if len(fi) > 1 else fx
    return {"fl_x": fx, "fl_y": fy, "cx": float(camera.principal_point_x), "cy": float(camera.principal_point_y),
            "w": int(camera.width), "h": int(camera.height)}


class Undistorter:
    """Remap from a COLMAP camera to the pinhole camera of :func:`pinhole_intrinsics`."""

    def __init__(self, camera):
        self.model = model_name(camera)
        self.K = pinhole_intrinsics(camera)
        self.identity = self.model in PINHOLE_MODELS
        persp = camera.is_perspective() if callable(getattr(camera, "is_perspective", None)) else True
        if not persp:
            raise ValueError(f"camera model {self.model} is not a perspective model; only perspective cameras can be undistorted to a pinhole")
        if self.identity:
            self.map_x = self.map_y = None
            self.valid = None
            return
        w, h = self.K["w"], self.K["h"]
        u, v = np.meshgrid(np.arange(w, dtype=np.float64) + 0.5, np.arange(h, dtype=np.float64) + 0.5)
        x = (u - self.K["cx"]) / self.K["fl_x"]
        y = (v - self.K["cy"]) / self.K["fl_y"]
        pts = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], -1)
        uv = np.asarray(camera.img_from_cam(pts), dtype=np.float64)
        bad = ~np.isfinite(uv).all(1)
        uv[bad] = -1e6
        self.map_x = (uv[:, 0] - 0.5).reshape(h, w).astype(np.float32)
        self.map_y = (uv[:, 1] - 0.5).reshape(h, w).astype(np.float32)
        inside = (self.map_x >= 0) & (self.map_x <= w - 1) & (self.map_y >= 0) & (self.map_y <= h - 1)
        #: pixels of the pinhole image that see the source image (None: all of them)
        self.valid = None if inside.all() else inside

    def _check(self, a: np.ndarray, what: str) -> None:
        if a.shape[0] != self.K["h"] or a.shape[1] != self.K["w"]:
            raise ValueError(f"{what} is {a.shape[1]}x{a.shape[0]} but its COLMAP camera is {self.K['w']}x{self.K['h']}")

    def image(self, img: np.ndarray, what: str = "image") -> np.ndarray:
        import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

        self._check(img, what)
        if self.identity:
            return img
        return cv2.remap(img, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def mask(self, m: np.ndarray, fill: int = 255, what: str = "mask") -> np.ndarray:
        import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

        self._check(m, what)
        if self.identity:
            return m
        out = cv2.remap(m, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=fill)
        if self.valid is not None:
            out[~self.valid] = fill  # the same footprint as the training masks
        return out


def write_ply(path: str | Path, xyz: np.ndarray, rgb: np.ndarray) -> None:
    """Binary little-endian PLY with float32 x, y, z and uint8 red, green, blue."""
    xyz = np.asarray(xyz, np.float32).reshape(-1, 3)
    rgb = np.asarray(rgb, np.uint8).reshape(-1, 3)
    rec = np.empty(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = xyz.T
    rec["red"], rec["green"], rec["blue"] = rgb.T
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(xyz)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(rec.tobytes())


def read_ply_xyz(path: str | Path) -> np.ndarray:
    """Read back the x, y, z of a PLY written by :func:`write_ply` (for tests and tools)."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    n = int([ln for ln in data[:end].decode().splitlines() if ln.startswith("element vertex")][0].split()[-1])
    rec = np.frombuffer(data[end:], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")], count=n)
    return np.stack([rec["x"], rec["y"], rec["z"]], -1)


def points_seen_by(rec, image_ids: set[int]) -> tuple[np.ndarray, np.ndarray]:
    """xyz, rgb of the reconstruction's 3D points observed by at least one of ``image_ids``."""
    xyz, rgb = [], []
    for _, p in rec.points3D.items():
        if any(el.image_id in image_ids for el in p.track.elements):
            xyz.append(p.xyz)
            rgb.append(p.color)
    if not xyz:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8)
    return np.asarray(xyz, np.float32), np.asarray(rgb, np.uint8)


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity (s, R, t) minimising sum |s R src_i + t - dst_i|^2 (Umeyama 1991). src, dst: [N, 3]."""
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    cov = xd.T @ xs / len(src)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    var_s = (xs**2).sum() / len(src)
    s = float(np.trace(np.diag(D) @ S) / var_s)
    t = mu_d - s * R @ mu_s
    return s, R, t


def pose_errors(est_c2w: np.ndarray, gt_c2w: np.ndarray) -> dict:
    """Align estimated camera centres to ground truth by a similarity, then per-camera rotation (degrees) and
    centre errors (in ground-truth units). est_c2w, gt_c2w: [N, 4, 4] camera-to-world, same axis convention."""
    s, R, t = umeyama(est_c2w[:, :3, 3], gt_c2w[:, :3, 3])
    centres = (s * (R @ est_c2w[:, :3, 3].T)).T + t
    rot = R @ est_c2w[:, :3, :3]
    rel = np.einsum("nji,njk->nik", gt_c2w[:, :3, :3], rot)
    ang = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return {"scale": s, "rotation_deg": ang, "translation": np.linalg.norm(centres - gt_c2w[:, :3, 3], axis=1)}


@dataclass
class CaptureView:
    """One registered image to export: the pycolmap Image, its source file, the output stem and (optionally) a
    binary ground-truth change mask file (0 / >127) to write as change/<stem>.png."""

    image: object
    source: Path
    stem: str
    gt_mask: Path | None = None


def binary_change_mask(path: Path, size: tuple[int, int]) -> tuple[np.ndarray, bool]:
    """Read a binary mask (any 8/16-bit grey or colour image; changed where > 127 as in the PASLCD protocol) as
    uint8 0/1 of ``size`` = (w, h). Returns (mask, resized); a different aspect ratio is an error."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise ScenePairError(f"{path}: ground-truth mask cannot be read as an image")
    if m.ndim == 3:
        m = m[..., :3].max(-1)
    if m.dtype == np.uint16:
        m = (m >> 8).astype(np.uint8)
    m = (m > 127).astype(np.uint8)
    w, h = size
    resized = False
    if m.shape != (h, w):
        if abs(m.shape[1] / m.shape[0] - w / h) > 0.01:
            raise ScenePairError(f"{path}: mask is {m.shape[1]}x{m.shape[0]} but its image is {w}x{h} (different aspect ratio)")
        m = cv2.resize(m, (w, h), interpolation=cv2.INTER_NEAREST)
        resized = True
    return m, resized


def write_colmap_capture(rec, views: list[CaptureView], cdir: Path, split: bool) -> dict:
    """Undistort and write one capture: images/<stem>.png, transforms.json (camera-to-world, OpenGL axes, the
    model's world frame), sparse_pc.ply (points seen by this capture, as ``ply_file_path``), change/<stem>.png
    for views with a ground-truth mask, and masks/<stem>.png (nerfstudio ``mask_path``: 255 observed, 0 outside
    the source image) when undistortion leaves pixels that the source image does not cover. ``split``: write the every-5th train/test split (after/).
    Returns {"masks_resized": [...]}."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    stems = [v.stem for v in views]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise ScenePairError(f"{cdir.name}: several images map to the stem(s) {dup[:5]}; file stems must be unique per capture")
    und: dict[int, Undistorter] = {}
    frames, resized = [], []
    for v in sorted(views, key=lambda v: v.stem):
        im = v.image
        cam = rec.cameras[im.camera_id]
        if im.camera_id not in und:
            und[im.camera_id] = Undistorter(cam)
        img = cv2.imread(str(v.source), cv2.IMREAD_COLOR)
        if img is None:
            raise ScenePairError(f"{v.source}: image of COLMAP image '{im.name}' cannot be read")
        out = und[im.camera_id].image(img, what=str(v.source))
        (cdir / "images").mkdir(parents=True, exist_ok=True)
        if not cv2.imwrite(str(cdir / "images" / f"{v.stem}.png"), out):
            raise OSError(f"cannot write {cdir / 'images' / f'{v.stem}.png'}")
        fr = {"file_path": f"images/{v.stem}.png", "transform_matrix": c2w_opengl(im), "colmap_im_id": int(im.image_id)}
        fr.update(pinhole_intrinsics(cam))
        fr["_valid"] = und[im.camera_id].valid
        if v.gt_mask is not None:
            m, rs = binary_change_mask(v.gt_mask, (int(cam.width), int(cam.height)))
            if rs:
                resized.append(v.stem)
            write_change_mask(cdir / "change" / f"{v.stem}.png", und[im.camera_id].mask(m, fill=255, what=str(v.gt_mask)))
            fr["change_mask_path"] = f"change/{v.stem}.png"
        frames.append(fr)
    # pixels that leave the source image after undistortion: nerfstudio training masks (0 = not observed); nerfstudio
    # wants mask_path on every frame or on none
    if any(f["_valid"] is not None for f in frames):
        for f in frames:
            valid = f["_valid"] if f["_valid"] is not None else np.ones((f["h"], f["w"]), bool)
            stem = Path(f["file_path"]).stem
            (cdir / "masks").mkdir(parents=True, exist_ok=True)
            if not cv2.imwrite(str(cdir / "masks" / f"{stem}.png"), valid.astype(np.uint8) * 255):
                raise OSError(f"cannot write {cdir / 'masks' / f'{stem}.png'}")
            f["mask_path"] = f"masks/{stem}.png"
    for f in frames:
        f.pop("_valid")
    keys = ("fl_x", "fl_y", "cx", "cy", "w", "h")
    shared = len({tuple(f[k] for k in keys) for f in frames}) == 1
    K = {k: frames[0][k] for k in keys} if shared else {}
    if shared:
        for f in frames:
            for k in keys:
                f.pop(k)
    K.update(camera_model="OPENCV", k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    xyz, rgb = points_seen_by(rec, {v.image.image_id for v in views})
    write_ply(cdir / "sparse_pc.ply", xyz, rgb)
    extra = {"ply_file_path": "sparse_pc.ply"}
    if split:
        train, test = default_split([f["file_path"] for f in frames])
        write_transforms(cdir / "transforms.json", make_transforms(K, frames, train, test, **extra))
    else:
        write_transforms(cdir / "transforms.json", make_transforms(K, frames, **extra))
    return {"masks_resized": resized}
