"""Procedural table-top scenes and scene pairs for the synthetic benchmark (no renderer imports here).

World frame: metres, +Z up, the table-top centred at the origin (the ground plane is z = 0).
Everything is generated from seeds: textures, layouts, trajectories. Nothing is downloaded.

A :class:`PairSpec` holds two :class:`SceneState` (before, after) and a list of labelled changes. Lighting changes
live in :class:`Lighting` and are never labelled as change.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

# --------------------------------------------------------------------------------------------------------------
# Scene description
# --------------------------------------------------------------------------------------------------------------

MaterialKind = Literal["diffuse", "roughplastic", "plastic", "roughconductor", "dielectric"]
ShapeKind = Literal["box", "sphere", "cylinder", "rod"]


@dataclass
class Material:
    """A BSDF. ``texture`` names a procedural texture (see :func:`make_texture`) and overrides ``color``."""

    kind: MaterialKind = "diffuse"
    color: tuple[float, float, float] = (0.5, 0.5, 0.5)
    texture: str | None = None
    texture_seed: int = 0
    alpha: float = 0.1  # GGX roughness (roughplastic / roughconductor)
    metal: str = "Cu"  # roughconductor: Mitsuba's built-in conductor name
    ior: float = 1.5  # dielectric (transparent): interior index of refraction; ``color`` tints the transmission


@dataclass
class SceneObject:
    """An object standing on the table. ``size`` is (sx, sy, sz) for boxes, (r, r, 2r) for spheres, (r, r, h) for
    cylinders and rods. ``yaw_deg`` rotates about +Z."""

    name: str
    instance_id: int
    shape: ShapeKind
    position: tuple[float, float]
    size: tuple[float, float, float]
    material: Material
    yaw_deg: float = 0.0
    category: str = ""  # 'diffuse textured', 'glossy', 'specular', 'metal', 'thin' (documentation only)
    base_z: float = 0.0  # height of the surface it stands on (0: the floor; a platform's top otherwise)

    @property
    def footprint_radius(self) -> float:
        if self.shape == "box":
            return 0.5 * math.hypot(self.size[0], self.size[1])
        if self.shape == "rod":
            return ROD_BASE_RADIUS
        return self.size[0]


@dataclass
class Lighting:
    """An area light (rectangle facing down) and an environment map (procedural sky)."""

    light_position: tuple[float, float, float] = (0.6, -0.5, 2.2)
    light_size: float = 0.9
    light_radiance: tuple[float, float, float] = (9.0, 8.6, 8.0)
    env_rotation_deg: float = 0.0
    env_scale: float = 1.0
    env_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    env_seed: int = 0


GROUND_ID = 1
#: Instance ids of a :class:`Room`'s support/background surfaces (the floor is ``GROUND_ID``).
WALL_IDS = (2, 3, 4, 5)
RUG_ID = 6
PLATFORM_ID = 7
#: First instance id of objects in suite scenes (ids below are environment, floor and support surfaces).
FIRST_OBJECT_ID = 10
ROD_BASE_RADIUS = 0.06  # a rod stands on a small disk base
GROUND_HALF_SIZE = 3.0  # the ground is a 6 m x 6 m square with one (untiled) texture: repeats confuse SfM
GROUND_TEXTURE_SIZE = 1536  # ~4 mm per texel


@dataclass
class Support:
    """A support or background surface of a room (never labelled as change): a box from ``z = 0`` to ``size[2]``
    centred at ``center`` (x, y) and turned by ``yaw_deg``."""

    name: str
    instance_id: int
    role: Literal["wall", "rug", "platform"]
    center: tuple[float, float]
    size: tuple[float, float, float]
    material: Material
    yaw_deg: float = 0.0


@dataclass
class Room:
    """Walls (thin boxes of ``wall_height`` at +-half_x, +-half_y; a wall may be left out), an optional rug and an
    optional platform (a low box objects can stand on). The floor is the ground plane (``GROUND_ID``); the ceiling is
    open (the environment map shows above the walls)."""

    supports: list[Support]

    def platform(self) -> Support | None:
        return next((s for s in self.supports if s.role == "platform"), None)


@dataclass
class SceneState:
    objects: list[SceneObject]
    lighting: Lighting
    ground_seed: int = 0
    room: Room | None = None  # None: the open table-top of the six fixed pairs
    exposure: float = 1.0  # camera exposure: linear radiance is multiplied by it before the sRGB conversion

    def by_name(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def supports(self) -> list[Support]:
        return list(self.room.supports) if self.room is not None else []

    def instance_names(self) -> dict[int, str]:
        out = {0: "environment (no surface)", GROUND_ID: "ground"}
        out.update({s.instance_id: s.name for s in self.supports()})
        out.update({o.instance_id: o.name for o in self.objects})
        return out


@dataclass
class Change:
    """A labelled change: ``kind`` 'geometric' (op move/add/remove) or 'appearance' (op recolor/retexture)."""

    object: str
    instance_id: int
    kind: Literal["geometric", "appearance"]
    op: str
    detail: dict = field(default_factory=dict)


@dataclass
class PairSpec:
    name: str
    kind: str  # 'geometric', 'appearance', 'mixed', 'lighting', 'none'
    notes: str
    before: SceneState
    after: SceneState
    changes: list[Change]
    seed: int
    orbits: tuple["Orbit", "Orbit"] | None = None  # (before, after) trajectories; None: BEFORE_ORBIT, AFTER_ORBIT
    change_type: str = ""  # suite pairs: move/add/remove/repaint/retexture/multi/none/relit (see synth_suite)
    nuisances: list[str] = field(default_factory=list)  # suite pairs: relight, exposure, trajectory


# --------------------------------------------------------------------------------------------------------------
# Procedural textures (float32 HxWx3 in [0, 1], linear reflectance)
# --------------------------------------------------------------------------------------------------------------


def _value_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Smooth value noise: a random grid (cells x cells, periodic) upsampled bicubically-ish (cosine)."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    g = rng.random((cells, cells)).astype(np.float32)
    g = np.pad(g, 1, mode="wrap")
    big = cv2.resize(g, ((cells + 2) * size // cells, (cells + 2) * size // cells), interpolation=cv2.INTER_CUBIC)
    o = size // cells
    return np.clip(big[o : o + size, o : o + size], 0, 1)


def make_texture(name: str, seed: int, size: int = 512) -> np.ndarray:
    """A procedural texture by name. Textures have structure at several scales so that SIFT finds features."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    rng = np.random.default_rng(seed)
    if name == "ground":
        base = np.stack([_value_noise(rng, size, 6) for _ in range(3)], -1)
        pal = np.array([[0.55, 0.42, 0.30], [0.35, 0.40, 0.45], [0.60, 0.55, 0.45]], np.float32)
        img = (base[..., :1] * pal[0] + base[..., 1:2] * pal[1] + base[..., 2:3] * pal[2]) / 1.5
        # medium-scale tiles and blobs
        for _ in range(int(size * size / 1600)):
            # strong luminance contrast (SIFT works on grey levels), muted colour (objects stand out)
            lum = float(rng.uniform(0.08, 0.92))
            c = lum + 0.35 * (rng.random(3).astype(np.float32) - 0.5)
            x, y = rng.integers(0, size, 2)
            r = int(rng.integers(size // 160 + 2, size // 45 + 3))
            if rng.random() < 0.5:
                cv2.circle(img, (int(x), int(y)), r, c.tolist(), -1, lineType=cv2.LINE_AA)
            else:
                cv2.rectangle(img, (int(x - r), int(y - r)), (int(x + r), int(y + r // 2)), c.tolist(), -1)
        img *= 0.75 + 0.5 * _value_noise(rng, size, 64)[..., None]
    elif name in ("patches", "patches2"):
        n = 8
        cells = rng.random((n, n, 3)).astype(np.float32) * 0.8 + 0.1
        img = cv2.resize(cells, (size, size), interpolation=cv2.INTER_NEAREST)
        for _ in range(40):
            c = (rng.random(3) * 0.9 + 0.05).tolist()
            x, y = rng.integers(0, size, 2)
            cv2.circle(img, (int(x), int(y)), int(rng.integers(size // 40, size // 12)), c, -1, lineType=cv2.LINE_AA)
    elif name == "stripes":
        yy = np.arange(size, dtype=np.float32)[:, None] / size
        xx = np.arange(size, dtype=np.float32)[None, :] / size
        c0, c1, c2 = (rng.random((3, 3)) * 0.8 + 0.1).astype(np.float32)
        s = np.sin(2 * np.pi * (6 * yy + 0.5 * np.sin(2 * np.pi * 3 * xx)))
        img = np.where(s[..., None] > 0, c0, c1) * (0.8 + 0.2 * _value_noise(rng, size, 16)[..., None])
        for _ in range(25):
            x, y = rng.integers(0, size, 2)
            cv2.circle(img, (int(x), int(y)), size // 30, c2.tolist(), -1, lineType=cv2.LINE_AA)
    elif name == "dots":
        img = np.ones((size, size, 3), np.float32) * (rng.random(3).astype(np.float32) * 0.5 + 0.4)
        for _ in range(120):
            c = (rng.random(3) * 0.8).tolist()
            x, y = rng.integers(0, size, 2)
            cv2.circle(img, (int(x), int(y)), int(rng.integers(size // 60, size // 20)), c, -1, lineType=cv2.LINE_AA)
    elif name == "cover":
        img = np.ones((size, size, 3), np.float32) * (rng.random(3).astype(np.float32) * 0.6 + 0.2)
        for _ in range(30):
            c = (rng.random(3) * 0.9 + 0.05).tolist()
            x0, y0 = rng.integers(0, size, 2)
            w, h = rng.integers(size // 20, size // 4, 2)
            cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + w), int(y0 + h // 3)), c, -1)
    elif name == "checker":
        n = int(rng.integers(4, 11))
        c0, c1 = (rng.random((2, 3)) * 0.8 + 0.1).astype(np.float32)
        yy, xx = np.mgrid[0:size, 0:size] * n // size
        img = np.where(((yy + xx) % 2 == 0)[..., None], c0, c1) * (0.85 + 0.15 * _value_noise(rng, size, 8)[..., None])
    elif name == "wall":
        # painted plaster: a muted base colour, low-frequency mottling and a few "posters"
        base = (rng.random(3).astype(np.float32) * 0.35 + 0.45)
        img = np.ones((size, size, 3), np.float32) * base
        img *= (0.8 + 0.35 * _value_noise(rng, size, 12))[..., None]
        for _ in range(int(rng.integers(2, 6))):
            c = (rng.random(3) * 0.7 + 0.1).tolist()
            x0, y0 = rng.integers(0, size, 2)
            w, h = rng.integers(size // 12, size // 4, 2)
            cv2.rectangle(img, (int(x0), int(y0)), (int(x0 + w), int(y0 + h)), c, -1)
    else:
        raise ValueError(f"unknown texture {name!r}")
    return np.clip(img, 0.02, 0.95).astype(np.float32)


def make_envmap(lighting: Lighting, width: int = 256) -> np.ndarray:
    """Equirectangular sky (float32 HxWx3, linear radiance), in Mitsuba's envmap frame (+Y up before to_world)."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    h = width // 2
    rng = np.random.default_rng(lighting.env_seed)
    v = (np.arange(h, dtype=np.float32) + 0.5) / h  # 0 = zenith, 1 = nadir
    elev = (0.5 - v) * np.pi
    sky = np.where(
        elev[:, None] > 0,
        (np.array([0.35, 0.55, 0.95], np.float32) * np.sin(elev)[:, None] + np.array([0.95, 0.90, 0.85], np.float32) * (1 - np.sin(elev))[:, None]),
        np.array([0.25, 0.22, 0.20], np.float32),
    ).astype(np.float32)
    img = np.repeat(sky[:, None, :], width, axis=1) * 0.6
    # soft "windows" near the horizon give metal and specular objects something to reflect
    for _ in range(4):
        x = int(rng.integers(0, width))
        y = int(rng.integers(int(h * 0.22), int(h * 0.42)))
        ww, hh = int(rng.integers(width // 24, width // 10)), int(rng.integers(h // 14, h // 7))
        cv2.rectangle(img, (x, y), (x + ww, y + hh), (3.0, 2.9, 2.7), -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    img *= lighting.env_scale * np.asarray(lighting.env_tint, np.float32)
    return img.astype(np.float32)


# --------------------------------------------------------------------------------------------------------------
# Layouts and pairs
# --------------------------------------------------------------------------------------------------------------

TABLE_RADIUS = 0.55  # objects are placed within this radius of the origin


def _base_objects() -> list[SceneObject]:
    """The object roster (positions are assigned by :func:`_layout`)."""
    return [
        SceneObject("crate", 2, "box", (0, 0), (0.28, 0.24, 0.20), Material("diffuse", texture="patches", texture_seed=11), 20, "diffuse textured"),
        SceneObject("globe", 3, "sphere", (0, 0), (0.12, 0.12, 0.24), Material("diffuse", texture="stripes", texture_seed=12), 0, "diffuse textured"),
        SceneObject("vase", 4, "cylinder", (0, 0), (0.075, 0.075, 0.30), Material("roughplastic", color=(0.70, 0.15, 0.12), alpha=0.12), 0, "glossy"),
        SceneObject("orb", 5, "sphere", (0, 0), (0.10, 0.10, 0.20), Material("plastic", color=(0.08, 0.25, 0.55)), 0, "specular"),
        SceneObject("block", 6, "box", (0, 0), (0.16, 0.12, 0.14), Material("roughconductor", metal="Cu", alpha=0.08), -35, "metal"),
        SceneObject("pole", 7, "rod", (0, 0), (0.012, 0.012, 0.45), Material("diffuse", color=(0.85, 0.75, 0.10)), 0, "thin"),
        SceneObject("book", 8, "box", (0, 0), (0.24, 0.17, 0.035), Material("diffuse", texture="cover", texture_seed=13), 55, "diffuse textured, thin"),
    ]


def _extra_object() -> SceneObject:
    return SceneObject("mug", 9, "cylinder", (0, 0), (0.06, 0.06, 0.13), Material("diffuse", texture="dots", texture_seed=14), 0, "diffuse textured")


def _fits(pos: tuple[float, float], r: float, placed: list[tuple[tuple[float, float], float]], margin: float = 0.04) -> bool:
    if math.hypot(*pos) + r > TABLE_RADIUS + 0.1:
        return False
    return all(math.hypot(pos[0] - p[0], pos[1] - p[1]) >= r + pr + margin for p, pr in placed)


def _free_spot(rng: np.random.Generator, r: float, placed: list[tuple[tuple[float, float], float]], avoid: tuple[float, float] | None = None, min_shift: float = 0.0) -> tuple[float, float]:
    for _ in range(5000):
        rad = TABLE_RADIUS * math.sqrt(rng.random())
        ang = 2 * math.pi * rng.random()
        pos = (round(rad * math.cos(ang), 4), round(rad * math.sin(ang), 4))
        if avoid is not None and math.hypot(pos[0] - avoid[0], pos[1] - avoid[1]) < min_shift:
            continue
        if _fits(pos, r, placed):
            return pos
    raise RuntimeError("could not place an object on the table: too crowded for this seed")


def _layout(seed: int, objects: list[SceneObject]) -> list[SceneObject]:
    rng = np.random.default_rng(seed)
    placed: list[tuple[tuple[float, float], float]] = []
    out = []
    for o in objects:
        pos = _free_spot(rng, o.footprint_radius, placed)
        placed.append((pos, o.footprint_radius))
        out.append(replace(o, position=pos))
    return out


def base_scene(seed: int) -> SceneState:
    """The unchanged table-top for a layout seed."""
    return SceneState(objects=_layout(seed, _base_objects()), lighting=Lighting(env_seed=seed), ground_seed=seed)


def _placed(state: SceneState, exclude: str | None = None) -> list[tuple[tuple[float, float], float]]:
    return [(o.position, o.footprint_radius) for o in state.objects if o.name != exclude]


PAIR_NAMES = ("geometric_move", "geometric_add_remove", "appearance_recolor", "mixed_move_recolor", "lighting_relit", "nochange")


def make_pair(name: str, seed: int = 0) -> PairSpec:
    """The named pair for a seed (the layout seed is derived from the seed and the pair's name)."""
    if name not in PAIR_NAMES:
        raise ValueError(f"unknown pair {name!r}; choose from {', '.join(PAIR_NAMES)}")
    lseed = seed * 1000 + PAIR_NAMES.index(name) + 1
    before = base_scene(lseed)
    after = copy.deepcopy(before)
    rng = np.random.default_rng(lseed + 7)
    changes: list[Change] = []

    def move(obj_name: str, yaw_delta: float) -> None:
        o = after.by_name(obj_name)
        new = _free_spot(rng, o.footprint_radius, _placed(after, exclude=obj_name), avoid=o.position, min_shift=o.footprint_radius * 2 + 0.05)
        changes.append(Change(obj_name, o.instance_id, "geometric", "move", {"before": {"position": list(o.position), "yaw_deg": o.yaw_deg}, "after": {"position": list(new), "yaw_deg": o.yaw_deg + yaw_delta}}))
        o.position, o.yaw_deg = new, o.yaw_deg + yaw_delta

    def recolor(obj_name: str, **mat: object) -> None:
        o = after.by_name(obj_name)
        old = copy.deepcopy(o.material)
        o.material = replace(o.material, **mat)  # type: ignore[arg-type]
        op = "retexture" if "texture_seed" in mat or "texture" in mat else "recolor"
        changes.append(Change(obj_name, o.instance_id, "appearance", op, {"before": old.__dict__, "after": o.material.__dict__}))

    if name == "geometric_move":
        kind, notes = "geometric", "The textured crate and the glossy vase are moved (and the crate turned); nothing else changes."
        move("crate", 35.0)
        move("vase", 0.0)
    elif name == "geometric_add_remove":
        kind, notes = "geometric", "The thin pole is removed (its former place counts as changed) and a textured mug is added."
        pole = after.by_name("pole")
        after.objects = [o for o in after.objects if o.name != "pole"]
        changes.append(Change("pole", pole.instance_id, "geometric", "remove", {"before": {"position": list(pole.position)}}))
        mug = _extra_object()
        mug = replace(mug, position=_free_spot(rng, mug.footprint_radius, _placed(after)))
        after.objects.append(mug)
        changes.append(Change("mug", mug.instance_id, "geometric", "add", {"after": {"position": list(mug.position)}}))
    elif name == "appearance_recolor":
        kind, notes = "appearance", "The globe gets a new texture and the glossy vase a new colour; geometry is unchanged."
        recolor("globe", texture_seed=112)
        recolor("vase", color=(0.12, 0.55, 0.20))
    elif name == "mixed_move_recolor":
        kind, notes = "mixed", "The metal block is moved (geometric) and the book gets a new cover (appearance)."
        move("block", -25.0)
        recolor("book", texture_seed=113)
    elif name == "lighting_relit":
        kind, notes = "lighting", "Same geometry and materials; the area light moves and turns warmer, the sky rotates and dims. Never labelled as change."
        after.lighting = replace(
            after.lighting, light_position=(-0.7, 0.4, 2.0), light_radiance=(11.0, 7.5, 4.5), env_rotation_deg=130.0, env_scale=0.7, env_tint=(1.0, 0.9, 0.8)
        )
    else:  # nochange
        kind, notes = "none", "Two independent captures (different trajectories and noise) of an unchanged scene: for the false-positive protocol."
    return PairSpec(name=name, kind=kind, notes=notes, before=before, after=after, changes=changes, seed=seed)


# --------------------------------------------------------------------------------------------------------------
# Trajectories (camera-to-world, OpenGL convention: camera looks along -Z, +Y up)
# --------------------------------------------------------------------------------------------------------------


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = np.array([0.0, 0.0, 1.0])) -> np.ndarray:
    """OpenGL camera-to-world looking from ``eye`` at ``target``."""
    fwd = target - eye
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right)
    cup = np.cross(right, fwd)
    c2w = np.eye(4)
    c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = right, cup, -fwd, eye
    return c2w


@dataclass(frozen=True)
class Orbit:
    """A wobbling orbit around the table: radius and height vary sinusoidally along one turn."""

    phase_deg: float
    radius: float
    height: float
    radius_wobble: float
    height_wobble: float
    radius_cycles: int
    height_cycles: int
    target_jitter: float = 0.04
    target_z: float = 0.08  # height of the look-at point above the floor

    def poses(self, n: int, seed: int) -> list[np.ndarray]:
        rng = np.random.default_rng(seed)
        out = []
        for i in range(n):
            t = i / n
            ang = math.radians(self.phase_deg) + 2 * math.pi * t
            r = self.radius * (1 + self.radius_wobble * math.sin(2 * math.pi * self.radius_cycles * t))
            h = self.height + self.height_wobble * math.cos(2 * math.pi * self.height_cycles * t)
            eye = np.array([r * math.cos(ang), r * math.sin(ang), h])
            target = np.array([0.0, 0.0, self.target_z]) + rng.uniform(-self.target_jitter, self.target_jitter, 3)
            out.append(look_at(eye, target))
        return out


BEFORE_ORBIT = Orbit(phase_deg=0.0, radius=1.35, height=0.90, radius_wobble=0.10, height_wobble=0.30, radius_cycles=3, height_cycles=2)
AFTER_ORBIT = Orbit(phase_deg=23.0, radius=1.15, height=0.80, radius_wobble=0.12, height_wobble=0.22, radius_cycles=2, height_cycles=3)
FOV_X_DEG = 55.0


def intrinsics(width: int, height: int, fov_x_deg: float = FOV_X_DEG) -> dict:
    fl = 0.5 * width / math.tan(math.radians(fov_x_deg) / 2)
    return {"fl_x": fl, "fl_y": fl, "cx": width / 2.0, "cy": height / 2.0, "w": int(width), "h": int(height)}
