"""Physically based synthetic scene pairs with ground truth, rendered with Mitsuba 3 on the CPU (``llvm_ad_rgb``).

Mitsuba is an optional extra (``pip install -e .[synth]`` plus Debian's ``libllvm19``); it is imported lazily by
:func:`require_mitsuba`, which fails with instructions when it is missing.

Output per pair (``../shared/spec/scene-pair-format.md``)::

    <pair>/before/{transforms.json, images/, depth/, instance/}
    <pair>/after/{transforms.json, images/, depth/, instance/, change/}   change/ only for after's test views
    <pair>/pair.json, <pair>/preview.png
"""

from __future__ import annotations

import glob
import json
import math
import os
import time
import zlib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data.colmap_utils import write_ply
from plenoci_ns.data.scene_pair import (
    APPEARANCE,
    GEOMETRIC,
    IGNORE,
    UNCHANGED,
    default_split,
    load_transforms,
    make_transforms,
    split_of,
    write_change_mask,
    write_pair_json,
    write_transforms,
)

VARIANT = "llvm_ad_rgb"
_GL_TO_MI = np.diag([-1.0, 1.0, -1.0, 1.0])  # to_world = c2w_opengl @ diag(-1, 1, -1, 1)


class MitsubaUnavailable(RuntimeError):
    pass


class SceneRejected(RuntimeError):
    """The ray-cast pre-check rejected a scene before anything was rendered (the area light in view)."""


class InvisibleChange(SceneRejected):
    """A changed object is seen in no test view of after/ (raised from ray casts, before anything is rendered)."""


def _find_libllvm19() -> str | None:
    for pat in ("/usr/lib/x86_64-linux-gnu/libLLVM.so.19*", "/lib/x86_64-linux-gnu/libLLVM.so.19*", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so*",
                "/usr/lib/llvm-19/lib/libLLVM*.so*", "/usr/lib/aarch64-linux-gnu/libLLVM.so.19*"):
        hits = sorted(glob.glob(pat))
        if hits:
            return hits[0]
    return None


def require_mitsuba():
    """Import Mitsuba with the ``llvm_ad_rgb`` variant, pointing Dr.Jit at libLLVM 19 (older ones crash it)."""
    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        lib = _find_libllvm19()
        if lib is None:
            raise MitsubaUnavailable(
                "Mitsuba's llvm_ad_rgb variant needs libLLVM 19 (Debian's 14/15 crash it): run "
                "`apt-get install -y libllvm19` (the Makefile does this), or set DRJIT_LIBLLVM_PATH to a libLLVM 19 .so"
            )
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    try:
        import mitsuba as mi  # optional (the synth extra), and only after DRJIT_LIBLLVM_PATH is set
    except ImportError as e:
        raise MitsubaUnavailable("Mitsuba 3 is not installed: `pip install -e .[synth]` (mitsuba==3.9.1)") from e
    try:
        mi.set_variant(VARIANT)
    except Exception as e:  # noqa: BLE001 - report any variant failure with the fix
        raise MitsubaUnavailable(f"Mitsuba variant {VARIANT} failed to load ({e}); install libllvm19 and set DRJIT_LIBLLVM_PATH") from e
    return mi


# --------------------------------------------------------------------------------------------------------------
# Settings
# --------------------------------------------------------------------------------------------------------------


@dataclass
class RenderSettings:
    width: int = 256
    height: int = 192
    spp: int = 64  # a square number: the multi-jittered sampler stratifies on a sqrt(spp) x sqrt(spp) grid
    max_depth: int = 6
    n_before: int = 40
    n_after: int = 40
    ignore_px: int | None = None  # half-width of the boundary ignore band; None: max(1, round(width / 160))
    ignore_threshold: float = 0.05  # sRGB difference (0..1, 3x3 mean) above which an unchanged pixel is ignored
    points: int = 0  # >0: write sparse_pc.ply (ply_file_path) per capture, back-projected from train-view depth

    @staticmethod
    def small() -> "RenderSettings":
        return RenderSettings(width=96, height=72, spp=64, max_depth=6, n_before=32, n_after=30)

    def validate(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"resolution {self.width}x{self.height} is too small (>= 16x16)")
        if self.spp < 1 or self.max_depth < 1:
            raise ValueError("spp and max_depth must be >= 1")
        if math.isqrt(self.spp) ** 2 != self.spp:
            r = math.isqrt(self.spp)
            raise ValueError(f"spp={self.spp} is not a square number (the multi-jittered sampler needs one); use {r * r} or {(r + 1) ** 2}")
        if self.n_before < 2:
            raise ValueError("n_before must be >= 2")
        if self.n_after < 5:
            raise ValueError("n_after must be >= 5 (every 5th after view is held out for evaluation)")

    @property
    def band(self) -> int:
        return self.ignore_px if self.ignore_px is not None else max(1, round(self.width / 160))


# --------------------------------------------------------------------------------------------------------------
# One scene state as a Mitsuba scene
# --------------------------------------------------------------------------------------------------------------


def _srgb8(lin: np.ndarray) -> np.ndarray:
    c = np.clip(lin, 0.0, 1.0)
    s = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


class SceneRenderer:
    """A :class:`~plenoci_ns.data.synth_scenes.SceneState` loaded into Mitsuba, rendered from OpenGL c2w poses."""

    def __init__(self, state: S.SceneState, settings: RenderSettings, fov_x_deg: float = S.FOV_X_DEG):
        mi = require_mitsuba()
        self.mi, self.state, self.settings = mi, state, settings
        self.K = S.intrinsics(settings.width, settings.height, fov_x_deg)
        self._textures: dict[tuple[str, int], object] = {}
        scene_dict = self._scene_dict(fov_x_deg)
        self.scene = mi.load_dict(scene_dict)
        self.params = mi.traverse(self.scene)
        names = {"light": -1, "ground": S.GROUND_ID}
        names.update({sp.name: sp.instance_id for sp in state.supports()})
        names.update({o.name: o.instance_id for o in state.objects})
        self._shape_ids = []
        for sh in self.scene.shapes():
            key = sh.id().split("__")[0]
            if key not in names:
                raise RuntimeError(f"internal: shape {sh.id()} has no instance")
            self._shape_ids.append((mi.ShapePtr(sh), names[key]))

    # -- scene construction
    def _tex(self, name: str, seed: int, size: int) -> object:
        key = (name, seed)
        if key not in self._textures:
            self._textures[key] = self.mi.Bitmap(S.make_texture(name, seed, size))
        return self._textures[key]

    def _bsdf(self, m: S.Material) -> dict:
        refl = (
            {"type": "bitmap", "bitmap": self._tex(m.texture, m.texture_seed, 512), "filter_type": "bilinear"}
            if m.texture
            else {"type": "rgb", "value": list(m.color)}
        )
        if m.kind == "diffuse":
            return {"type": "diffuse", "reflectance": refl}
        if m.kind == "roughplastic":
            return {"type": "roughplastic", "distribution": "ggx", "alpha": m.alpha, "diffuse_reflectance": refl}
        if m.kind == "plastic":
            return {"type": "plastic", "diffuse_reflectance": refl}
        if m.kind == "roughconductor":
            return {"type": "roughconductor", "material": m.metal, "distribution": "ggx", "alpha": m.alpha}
        if m.kind == "dielectric":  # transparent (glass-like); the colour tints the transmission
            return {"type": "dielectric", "int_ior": m.ior, "ext_ior": 1.000277, "specular_transmittance": {"type": "rgb", "value": list(m.color)}}
        raise ValueError(m.kind)

    def _object_shapes(self, o: S.SceneObject) -> dict:
        T = self.mi.ScalarTransform4f
        x, y = o.position
        z0 = o.base_z
        rot = T().rotate([0, 0, 1], o.yaw_deg)
        bsdf = self._bsdf(o.material)
        if o.shape == "box":
            sx, sy, sz = o.size
            return {o.name: {"type": "cube", "to_world": T().translate([x, y, z0 + sz / 2]) @ rot @ T().scale([sx / 2, sy / 2, sz / 2]), "bsdf": bsdf}}
        if o.shape == "sphere":
            r = o.size[0]
            return {o.name: {"type": "sphere", "to_world": T().translate([x, y, z0 + r]) @ rot @ T().scale(r), "bsdf": bsdf}}
        if o.shape == "cylinder":
            r, _, h = o.size
            return {
                o.name: {"type": "cylinder", "to_world": T().translate([x, y, z0]) @ rot @ T().scale([r, r, h]), "bsdf": bsdf},
                f"{o.name}__cap": {"type": "disk", "to_world": T().translate([x, y, z0 + h]) @ rot @ T().scale(r), "bsdf": bsdf},
            }
        if o.shape == "rod":
            r, _, h = o.size
            br, bh = S.ROD_BASE_RADIUS, 0.015
            return {
                o.name: {"type": "cylinder", "to_world": T().translate([x, y, z0 + bh]) @ T().scale([r, r, h]), "bsdf": bsdf},
                f"{o.name}__cap": {"type": "disk", "to_world": T().translate([x, y, z0 + bh + h]) @ T().scale(r), "bsdf": bsdf},
                f"{o.name}__base": {"type": "cylinder", "to_world": T().translate([x, y, z0]) @ T().scale([br, br, bh]), "bsdf": bsdf},
                f"{o.name}__basecap": {"type": "disk", "to_world": T().translate([x, y, z0 + bh]) @ T().scale(br), "bsdf": bsdf},
            }
        raise ValueError(o.shape)

    def _support_shapes(self, sp: S.Support) -> dict:
        T = self.mi.ScalarTransform4f
        sx, sy, sz = sp.size
        return {sp.name: {"type": "cube", "bsdf": self._bsdf(sp.material),
                          "to_world": T().translate([sp.center[0], sp.center[1], sz / 2]) @ T().rotate([0, 0, 1], sp.yaw_deg) @ T().scale([sx / 2, sy / 2, sz / 2])}}

    def _scene_dict(self, fov_x_deg: float) -> dict:
        mi, st, L = self.mi, self.settings, self.state.lighting
        T = mi.ScalarTransform4f
        d: dict = {
            "type": "scene",
            "integrator": {"type": "path", "max_depth": st.max_depth},
            "sensor": {
                "type": "perspective",
                "fov": fov_x_deg,
                "fov_axis": "x",
                "near_clip": 0.01,
                "far_clip": 100.0,
                "to_world": T().look_at(origin=[2, 0, 1], target=[0, 0, 0], up=[0, 0, 1]),
                "film": {"type": "hdrfilm", "width": st.width, "height": st.height, "pixel_format": "rgb"},
                "sampler": {"type": "multijitter", "sample_count": st.spp},
            },
            "env": {
                "type": "envmap",
                "bitmap": mi.Bitmap(S.make_envmap(L)),
                "to_world": T().rotate([0, 0, 1], L.env_rotation_deg) @ T().rotate([1, 0, 0], 90),
            },
            "light": {
                "type": "rectangle",
                "to_world": T().translate(list(L.light_position)) @ T().scale(L.light_size / 2) @ T().rotate([1, 0, 0], 180),
                "emitter": {"type": "area", "radiance": {"type": "rgb", "value": list(L.light_radiance)}},
            },
            "ground": {
                "type": "rectangle",
                "to_world": T().scale([S.GROUND_HALF_SIZE, S.GROUND_HALF_SIZE, 1]),
                "bsdf": {"type": "diffuse", "reflectance": {"type": "bitmap", "bitmap": self._tex("ground", self.state.ground_seed, S.GROUND_TEXTURE_SIZE), "filter_type": "bilinear"}},
            },
        }
        for sp in self.state.supports():
            d.update(self._support_shapes(sp))
        for o in self.state.objects:
            d.update(self._object_shapes(o))
        return d

    # -- rendering
    def render(self, c2w: np.ndarray, seed: int) -> np.ndarray:
        """Linear RGB float32 [H, W, 3] from an OpenGL camera-to-world pose."""
        mi = self.mi
        self.params["sensor.to_world"] = mi.ScalarTransform4f((np.asarray(c2w) @ _GL_TO_MI).tolist())
        self.params.update()
        img = mi.render(self.scene, self.params, seed=int(seed) % (2**31), spp=self.settings.spp)
        return np.array(img, dtype=np.float32)[..., :3]

    def rays(self, c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre rays (origins, unit directions) [H*W, 3] in world space."""
        K, w, h = self.K, self.settings.width, self.settings.height
        u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        dirs = np.stack([(u - K["cx"]) / K["fl_x"], -(v - K["cy"]) / K["fl_y"], -np.ones_like(u)], -1).reshape(-1, 3)
        dirs = dirs @ np.asarray(c2w)[:3, :3].T
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        orig = np.broadcast_to(np.asarray(c2w)[:3, 3], dirs.shape)
        return orig, dirs

    def raycast(self, c2w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z-depth in metres along the viewing axis, 0 where no surface; instance ids uint8) at pixel centres.

        Depth comes from projecting the hit point (Mitsuba's ``si.t`` is measured from the near-clip plane).
        Instance ids come from comparing ``si.shape`` with each shape (the shape_index AOV is not stable).
        """
        mi = self.mi
        w, h = self.settings.width, self.settings.height
        o, d = self.rays(c2w)
        ray = mi.Ray3f(mi.Point3f(*[mi.Float(np.ascontiguousarray(o[:, i], dtype=np.float32)) for i in range(3)]),
                       mi.Vector3f(*[mi.Float(np.ascontiguousarray(d[:, i], dtype=np.float32)) for i in range(3)]))
        si = self.scene.ray_intersect(ray)
        valid = np.array(si.is_valid(), dtype=bool)
        p = np.stack([np.array(si.p.x), np.array(si.p.y), np.array(si.p.z)], -1)
        fwd = -np.asarray(c2w)[:3, 2]
        z = ((p - np.asarray(c2w)[:3, 3]) @ fwd).astype(np.float32)
        z[~valid] = 0.0
        inst = np.zeros(w * h, np.int16)
        for ptr, iid in self._shape_ids:
            inst[np.array(si.shape == ptr, dtype=bool)] = iid
        inst[~valid] = 0
        return z.reshape(h, w), inst.reshape(h, w)


# --------------------------------------------------------------------------------------------------------------
# Ground truth
# --------------------------------------------------------------------------------------------------------------


def change_mask(
    inst_after: np.ndarray,
    inst_before_at_after: np.ndarray,
    changes: list[S.Change],
    rgb_after: np.ndarray | None,
    rgb_before_at_after: np.ndarray | None,
    band: int,
    threshold: float,
) -> np.ndarray:
    """The class mask of one after view.

    1 where an object changed geometrically (union of its after silhouette and its before silhouette, both seen from
    this view: a removed object's former place counts), 2 on appearance-changed object pixels, 255 on a ``band``-pixel
    band at class boundaries and where the after render differs from the before scene rendered from this view (same
    noise seed) by more than ``threshold`` outside the change (shadows, reflections, interreflections), 0 elsewhere.
    """
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    geo_ids = [c.instance_id for c in changes if c.kind == "geometric"]
    app_ids = [c.instance_id for c in changes if c.kind == "appearance"]
    geo = np.isin(inst_after, geo_ids) | np.isin(inst_before_at_after, geo_ids)
    app = np.isin(inst_after, app_ids) & ~geo
    mask = np.full(inst_after.shape, UNCHANGED, np.uint8)
    mask[app] = APPEARANCE
    mask[geo] = GEOMETRIC
    ignore = np.zeros(mask.shape, bool)
    k = np.ones((2 * band + 1, 2 * band + 1), np.uint8)
    for c in (UNCHANGED, GEOMETRIC, APPEARANCE):
        m = (mask == c).astype(np.uint8)
        if m.any() and not m.all():
            ignore |= (cv2.dilate(m, k) > 0) & (m == 0)
    if rgb_after is not None and rgb_before_at_after is not None and changes:
        diff = np.abs(_srgb8(rgb_after).astype(np.float32) - _srgb8(rgb_before_at_after).astype(np.float32)).max(-1) / 255.0
        diff = cv2.blur(diff, (3, 3))
        indirect = (diff > threshold) & (mask == UNCHANGED)
        indirect = cv2.dilate(indirect.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        ignore |= indirect & (mask == UNCHANGED)
    mask[ignore] = IGNORE
    return mask


def overlay(rgb8: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = rgb8.astype(np.float32).copy()
    colors = {GEOMETRIC: (230, 40, 40), APPEARANCE: (40, 90, 240), IGNORE: (240, 220, 40)}
    for v, c in colors.items():
        m = mask == v
        out[m] = 0.4 * out[m] + 0.6 * np.asarray(c, np.float32)
    return out.astype(np.uint8)


# --------------------------------------------------------------------------------------------------------------
# A whole pair
# --------------------------------------------------------------------------------------------------------------


def _backproject(renderer: "SceneRenderer", c2w: np.ndarray, z: np.ndarray, rgb8: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points and colours of the pixels with a surface (pixel centres, z-depth)."""
    o, d = renderer.rays(c2w)
    fwd = -np.asarray(c2w)[:3, 2]
    zz = z.reshape(-1)
    hit = zz > 0
    t = zz[hit] / (d[hit] @ fwd)
    return (o[hit] + t[:, None] * d[hit]).astype(np.float32), rgb8.reshape(-1, 3)[hit]


def _view_seed(pair_seed: int, pair_name: str, capture: int, i: int) -> int:
    k = S.PAIR_NAMES.index(pair_name) if pair_name in S.PAIR_NAMES else zlib.crc32(pair_name.encode()) % 10_007
    return (pair_seed * 1_000_003 + k * 10_007 + capture * 100_003 + i * 7 + 1) % (2**31)


def _write_rgb(path: Path, rgb8: np.ndarray) -> None:
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), rgb8[..., ::-1]):
        raise OSError(f"cannot write {path}")


def _write_u8(path: Path, a: np.ndarray) -> None:
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), a.astype(np.uint8)):
        raise OSError(f"cannot write {path}")


def _write_u16(path: Path, a: np.ndarray) -> None:
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), a.astype(np.uint16)):
        raise OSError(f"cannot write {path}")


def _depth_mm(z: np.ndarray) -> np.ndarray:
    mm = np.round(z * 1000.0)
    mm[(mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


def generate_pair(spec: S.PairSpec, settings: RenderSettings, out: Path, progress: Callable[[int], None] | None = None) -> dict:
    """Render ``spec`` into the (empty, temporary) folder ``out``; returns the pair.json dict.

    ``progress(n)`` is called after each of the :func:`count_renders` renders.
    """
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    settings.validate()
    tick = progress or (lambda n: None)
    t0 = time.time()
    rb = SceneRenderer(spec.before, settings)
    same_scene = replace(spec.after, exposure=spec.before.exposure) == spec.before
    ra = rb if same_scene else SceneRenderer(spec.after, settings)
    # Ground truth compares the after view with the before scene seen from the same view under the *after* lighting
    # (and exposure), so that relighting is not mistaken for a shadow or reflection of a changed object.
    rgt = rb
    if spec.changes and (spec.before.lighting != spec.after.lighting or spec.before.room != spec.after.room):
        rgt = SceneRenderer(replace(spec.before, lighting=spec.after.lighting, room=spec.after.room), settings)
    t_load = time.time() - t0
    orbits = spec.orbits or (S.BEFORE_ORBIT, S.AFTER_ORBIT)
    poses = {"before": orbits[0].poses(settings.n_before, seed=spec.seed * 31 + 1),
             "after": orbits[1].poses(settings.n_after, seed=spec.seed * 31 + 2)}
    stems = {k: [f"frame_{i:04d}" for i in range(len(v))] for k, v in poses.items()}
    _, test_paths = default_split([f"images/{s}.png" for s in stems["after"]])
    test_stems = {Path(p).stem for p in test_paths}

    # Geometry first (ray casts only, milliseconds): fail before any rendering if a view sees the light or a changed
    # object is never visible in a test view.
    casts = {cap: [r.raycast(c2w) for c2w in poses[cap]] for cap, r in (("before", rb), ("after", ra))}
    for cap in ("before", "after"):
        for stem, (_, inst) in zip(stems[cap], casts[cap]):
            if (inst == -1).any():
                raise SceneRejected(f"{spec.name}/{cap}/{stem}: the area light is in view; camera path or light placement is wrong")
    inst_before_at = {}
    visible: dict[int, int] = {}
    if spec.changes:
        for stem, c2w, (_, inst) in zip(stems["after"], poses["after"], casts["after"]):
            if stem not in test_stems:
                continue
            inst_b = rb.raycast(c2w)[1]
            inst_before_at[stem] = inst_b
            m = change_mask(inst, inst_b, spec.changes, None, None, settings.band, settings.ignore_threshold)
            for c in spec.changes:
                seen = (inst == c.instance_id) | (inst_b == c.instance_id)
                if np.isin(m[seen], (GEOMETRIC, APPEARANCE)).any():
                    visible[c.instance_id] = visible.get(c.instance_id, 0) + 1
        hidden = [c.object for c in spec.changes if not visible.get(c.instance_id)]
        if hidden:
            raise InvisibleChange(f"{spec.name}: changed object(s) {hidden} not visible in any test view of after/; use more after views")

    frames: dict[str, list[dict]] = {"before": [], "after": []}
    change_stats: dict[str, dict] = {}
    preview = None
    t_render = {"before": 0.0, "after": 0.0, "gt": 0.0}
    cloud: dict[str, list] = {"before": [], "after": []}
    for ci, (cap, renderer) in enumerate((("before", rb), ("after", ra))):
        cdir = out / cap
        exposure = spec.before.exposure if cap == "before" else spec.after.exposure
        for i, (stem, c2w) in enumerate(zip(stems[cap], poses[cap])):
            seed = _view_seed(spec.seed, spec.name, ci, i)
            t = time.time()
            rgb = renderer.render(c2w, seed) * np.float32(exposure)
            z, inst = casts[cap][i]
            t_render[cap] += time.time() - t
            rgb8 = _srgb8(rgb)
            _write_rgb(cdir / "images" / f"{stem}.png", rgb8)
            _write_u16(cdir / "depth" / f"{stem}.png", _depth_mm(z))
            _write_u8(cdir / "instance" / f"{stem}.png", inst.astype(np.uint8))
            if settings.points > 0 and not (cap == "after" and stem in test_stems):
                cloud[cap].append(_backproject(renderer, c2w, z, rgb8))
            fr = {"file_path": f"images/{stem}.png", "transform_matrix": c2w, "depth_file_path": f"depth/{stem}.png", "instance_path": f"instance/{stem}.png"}
            tick(1)
            if cap == "after" and stem in test_stems:
                t = time.time()
                if spec.changes:
                    rgb_b = rgt.render(c2w, seed) * np.float32(spec.after.exposure)
                    mask = change_mask(inst, inst_before_at[stem], spec.changes, rgb, rgb_b, settings.band, settings.ignore_threshold)
                    tick(1)
                else:
                    rgb_b = None
                    mask = np.zeros(inst.shape, np.uint8)
                t_render["gt"] += time.time() - t
                write_change_mask(cdir / "change" / f"{stem}.png", mask)
                fr["change_mask_path"] = f"change/{stem}.png"
                n_changed = int(np.isin(mask, (GEOMETRIC, APPEARANCE)).sum())
                change_stats[stem] = {
                    "geometric_px": int((mask == GEOMETRIC).sum()),
                    "appearance_px": int((mask == APPEARANCE).sum()),
                    "ignore_px": int((mask == IGNORE).sum()),
                    "changed_fraction": round(n_changed / mask.size, 5),
                }
                if preview is None or n_changed > preview[0]:
                    preview = (n_changed, stem, c2w, seed, rgb8, rgb_b, mask)
            frames[cap].append(fr)
    K = dict(S.intrinsics(settings.width, settings.height), camera_model="OPENCV", k1=0.0, k2=0.0, p1=0.0, p2=0.0)
    extra: dict = {}
    if settings.points > 0:
        rng = np.random.default_rng(spec.seed * 31 + 3)
        for cap in ("before", "after"):
            xyz = np.concatenate([c[0] for c in cloud[cap]])
            rgb = np.concatenate([c[1] for c in cloud[cap]])
            keep = rng.choice(len(xyz), size=min(settings.points, len(xyz)), replace=False)
            write_ply(out / cap / "sparse_pc.ply", xyz[keep], rgb[keep])
        extra = {"ply_file_path": "sparse_pc.ply"}
    write_transforms(out / "before" / "transforms.json", make_transforms(K, frames["before"], **extra))
    train_after = [f["file_path"] for f in frames["after"] if Path(f["file_path"]).stem not in test_stems]
    write_transforms(out / "after" / "transforms.json", make_transforms(K, frames["after"], train_after, sorted(test_paths), **extra))

    # preview: before scene from the chosen after test view | after | after with the mask overlaid
    assert preview is not None
    _, pstem, pc2w, pseed, prgb8, prgb_b, pmask = preview
    before_view = _srgb8(prgb_b if prgb_b is not None else rb.render(pc2w, pseed) * np.float32(spec.before.exposure))
    panel = np.concatenate([before_view, prgb8, overlay(prgb8, pmask)], axis=1)
    scale = max(1, int(math.ceil(360 / settings.width)))
    panel = cv2.resize(panel, (panel.shape[1] * scale, panel.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    _write_rgb(out / "preview.png", panel)

    all_pos = np.array([p[:3, 3] for v in poses.values() for p in v])
    info = {
        "name": spec.name,
        "notes": spec.notes,
        "kind": spec.kind,
        "changes": [asdict(c) for c in spec.changes],
        "objects": {
            "before": [_obj_json(o) for o in spec.before.objects],
            "after": [_obj_json(o) for o in spec.after.objects],
        },
        "lighting": {"before": asdict(spec.before.lighting), "after": asdict(spec.after.lighting)},
        "exposure": {"before": spec.before.exposure, "after": spec.after.exposure},
        "room": {"before": asdict(spec.before.room) if spec.before.room else None, "after": asdict(spec.after.room) if spec.after.room else None},
        "trajectories": {k: asdict(o) for k, o in zip(("before", "after"), orbits)},
        "change_type": spec.change_type or spec.kind,
        "nuisances": list(spec.nuisances),
        "instances": {str(k): v for k, v in sorted({**spec.before.instance_names(), **spec.after.instance_names()}.items())},
        "instance_record": instance_record(spec),
        "instance_stats": _instance_stats(casts, stems, test_stems),
        "classes": {"0": "unchanged", "1": "geometric change", "2": "appearance change", "255": "ignore"},
        "world": {
            "units": "metres",
            "up": [0, 0, 1],
            "table_centre": [0, 0, 0],
            "scene_extent_m": round(float(2 * np.linalg.norm(all_pos[:, :2], axis=1).max()), 4),
            "camera_convention": "transform_matrix is camera-to-world, OpenGL (camera looks along -Z, +Y up)",
        },
        "points": (f"sparse_pc.ply per capture: {settings.points} points back-projected from the depth of train views "
                   "(ground-truth geometry, a stand-in for SfM points)") if settings.points else "none",
        "depth": {"unit": "millimetre (uint16 PNG)", "kind": "z-depth along the camera's viewing axis at pixel centres", "zero": "no surface (environment)"},
        "instance": {"format": "uint8 PNG, ids of 'instances', sampled at pixel centres"},
        "ground_truth": {
            "views": "test_filenames of after/ (every 5th, sorted by name, starting with the 5th)",
            "ignore_boundary_px": settings.band,
            "ignore_radiance_threshold": settings.ignore_threshold,
            "per_view": change_stats,
            "preview_view": pstem,
        },
        "render": {
            "renderer": f"mitsuba {_mitsuba_version()} {VARIANT}",
            "integrator": "path",
            "sampler": "multijitter",
            **{k: v for k, v in asdict(settings).items() if k not in ("ignore_px", "ignore_threshold")},
            "fov_x_deg": S.FOV_X_DEG,
            "seed": spec.seed,
            "seconds": {"scene_load": round(t_load, 2), **{k: round(v, 2) for k, v in t_render.items()}, "total": round(time.time() - t0, 2)},
            "note": "Mitsuba llvm_ad_rgb is not bit-exact between runs (about 1/255 on a few pixels)",
        },
        "generator": "ns-plenoci-synth (plenoci_ns.data.synth)",
    }
    write_pair_json(out, info)
    return info


def instance_record(spec: S.PairSpec) -> dict:
    """Which instance ids are objects and which are background/support surfaces, and which objects changed how.

    Written to ``pair.json["instance_record"]`` (read it with :func:`plenoci_ns.data.suite.load_instance_record`).
    Ids are the values of the ``instance_path`` maps; an object keeps its id in both captures.
    """
    roles: dict[int, dict] = {0: {"name": "environment (no surface)", "role": "environment"},
                              S.GROUND_ID: {"name": "ground", "role": "background"}}
    for st in (spec.before, spec.after):
        for sp in st.supports():
            roles[sp.instance_id] = {"name": sp.name, "role": "background" if sp.role == "wall" else "support"}
    ids_b = {o.instance_id for o in spec.before.objects}
    ids_a = {o.instance_id for o in spec.after.objects}
    for o in [*spec.before.objects, *spec.after.objects]:
        roles[o.instance_id] = {"name": o.name, "role": "object", "shape": o.shape, "category": o.category,
                                "material": o.material.kind, "in_before": o.instance_id in ids_b, "in_after": o.instance_id in ids_a,
                                "changes": []}
    for c in spec.changes:
        roles[c.instance_id]["changes"].append({"kind": c.kind, "op": c.op})
    objs = sorted(ids_b | ids_a)
    return {
        "format": "instance_path maps: uint8 PNG, these ids at pixel centres; 0 = environment (no surface)",
        "environment_id": 0,
        "background_ids": sorted(k for k, v in roles.items() if v["role"] == "background"),
        "support_ids": sorted(k for k, v in roles.items() if v["role"] == "support"),
        "object_ids": objs,
        "changed_ids": sorted({c.instance_id for c in spec.changes}),
        "unchanged_object_ids": [i for i in objs if not roles[i]["changes"]],
        "instances": {str(k): v for k, v in sorted(roles.items())},
    }


def _instance_stats(casts: dict, stems: dict, test_stems: set) -> dict:
    """Per capture and instance id: in how many views it is seen and its image fraction (median over the views it
    is seen in, and max), from the ground-truth instance maps."""
    out: dict[str, dict] = {}
    for cap, cl in casts.items():
        fr: dict[int, list[float]] = {}
        for _, inst in cl:
            ids, n = np.unique(inst, return_counts=True)
            for i, k in zip(ids.tolist(), n.tolist()):
                fr.setdefault(int(i), []).append(k / inst.size)
        out[cap] = {str(i): {"views": len(v), "median_fraction": round(float(np.median(v)), 5), "max_fraction": round(float(max(v)), 5)}
                    for i, v in sorted(fr.items())}
    return out


def _obj_json(o: S.SceneObject) -> dict:
    d = asdict(o)
    d["position"] = list(o.position)
    return d


def _mitsuba_version() -> str:
    import mitsuba as mi  # optional (the synth extra); require_mitsuba() has loaded it

    return mi.__version__


def count_renders(spec: S.PairSpec, settings: RenderSettings) -> int:
    n_test = len(default_split([f"{i:04d}" for i in range(settings.n_after)])[1])
    return settings.n_before + settings.n_after + (n_test if spec.changes else 0)


def add_points_from_depth(pair_dir: Path, n: int, seed: int = 0, overwrite: bool = False) -> dict[str, int]:
    """Give an already rendered pair ``sparse_pc.ply`` per capture (nerfstudio's ``ply_file_path``) afterwards.

    Same meaning as ``--points`` at render time: ``n`` coloured points back-projected from the ground-truth depth of
    the train views (after/'s test views excluded), a stand-in for SfM points. Here the depth is read back from the
    uint16 millimetre PNGs (<= 0.5 mm quantisation) instead of the renderer's float depth. Updates transforms.json
    (``ply_file_path``) and pair.json (``points``). Returns the number of points written per capture.
    """
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    pair_dir = Path(pair_dir)
    if n <= 0:
        raise ValueError("n must be > 0")
    rng = np.random.default_rng(seed)
    written = {}
    for cap in ("before", "after"):
        cdir = pair_dir / cap
        meta = load_transforms(cdir / "transforms.json")
        if "ply_file_path" in meta and not overwrite:
            raise FileExistsError(f"{cdir / 'transforms.json'} already has ply_file_path; pass overwrite=True to replace it")
        _, test = split_of(meta, cdir) if cap == "after" else ([], [])
        K = meta
        xyz_all, rgb_all = [], []
        for fr in meta["frames"]:
            if fr["file_path"] in test:
                continue
            d = cv2.imread(str(cdir / fr["depth_file_path"]), cv2.IMREAD_UNCHANGED)
            img = cv2.imread(str(cdir / fr["file_path"]), cv2.IMREAD_COLOR)
            if d is None or img is None:
                raise FileNotFoundError(f"{cdir}: cannot read {fr['depth_file_path']} or {fr['file_path']}")
            h, w = d.shape
            u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
            z = d.astype(np.float64) / 1000.0
            hit = d > 0
            cam = np.stack([(u - K["cx"]) / K["fl_x"] * z, -(v - K["cy"]) / K["fl_y"] * z, -z], -1)[hit]  # OpenGL camera
            c2w = np.asarray(fr["transform_matrix"], np.float64)
            xyz_all.append((cam @ c2w[:3, :3].T + c2w[:3, 3]).astype(np.float32))
            rgb_all.append(img[..., ::-1][hit])
        xyz, rgb = np.concatenate(xyz_all), np.concatenate(rgb_all)
        keep = rng.choice(len(xyz), size=min(n, len(xyz)), replace=False)
        write_ply(cdir / "sparse_pc.ply", xyz[keep], rgb[keep])
        raw = json.loads((cdir / "transforms.json").read_text())
        raw["ply_file_path"] = "sparse_pc.ply"
        (cdir / "transforms.json").write_text(json.dumps(raw, indent=2) + "\n")
        written[cap] = int(len(keep))
    pj = pair_dir / "pair.json"
    if pj.is_file():
        info = json.loads(pj.read_text())
        info["points"] = (f"sparse_pc.ply per capture: {n} points back-projected from the depth PNGs of the train views "
                          "(ground-truth geometry, a stand-in for SfM points; added after rendering)")
        pj.write_text(json.dumps(info, indent=2) + "\n")
    return written
