"""A randomized scene-change benchmark: many varied Mitsuba room pairs from one seed, in two fixed disjoint splits.

``suite_pair(seed, split, index)`` samples one :class:`~plenoci_ns.data.synth_scenes.PairSpec` without rendering
anything (pure numpy); :func:`generate_suite` renders a whole suite with :mod:`plenoci_ns.data.synth`.

Seed streams. Pair ``index`` of ``split`` draws every random number from
``numpy.random.SeedSequence(entropy=seed, spawn_key=(SPLIT_KEYS[split], index, attempt))``: the ``calib`` and
``test`` streams are disjoint by construction (different spawn keys give independent streams), and a pair never
depends on how many pairs the suite has. ``attempt`` is raised only when the ray-cast pre-check rejects a sampled
scene (a changed object no test view sees, or the light in view), or when the sampled room cannot hold its change
type (:class:`SampleRejected`: no spot to move an object to, a ``multi`` pair left with changes of one kind); the
attempt used is recorded in the manifest.

Change types (``PairSpec.change_type``): ``move``, ``add``, ``remove``, ``repaint`` (new colour or metal -- never
one that looks the same, :data:`LOOKALIKE_METALS` -- or a texture painted over), ``retexture`` (new texture),
``multi`` (2-3 changes of at least one geometric and one appearance kind), ``none`` (no change) and ``relit`` (no change, new lighting). Nuisances (never labelled as
change): ``relight`` (light moved and re-coloured, sky rotated and dimmed), ``exposure`` (the after capture's
exposure scaled by 0.55-0.75 or 1.3-1.6) and ``trajectory`` (a strongly different after path). Every pair has two
independently sampled trajectories; ``trajectory`` makes the difference large.

Schedules: ``standard`` (:data:`SCHEDULE`, the project's suite) and ``dense`` (:data:`DENSE_SCHEDULE`, every pair of
change type ``dense``: most of the room's objects change -- as many changes as 60 % of its objects at least,
geometric and appearance mixed -- so that the changed surfaces are a large share of the scene's, as on a shelf
restocked between two rounds; a regime the standard schedule lacks and that every statistic taken over the whole
scene, such as the gating's median anchor change, has to survive), and ``appearance``
(:data:`APPEARANCE_SCHEDULE`: six repaints and retextures of one object per cycle of eight, alone and under
relighting, exposure and another trajectory, with a relit and an exposure-changed pair without change; the standard
schedule has one retexture and one repaint in twelve pairs, too few to fit an appearance threshold on). A dense or
appearance suite is an extra set: render it with its own seed and folder.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import shutil
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data.scene_pair import AtomicOutputDir
from plenoci_ns.data.suite import validate_suite
from plenoci_ns.data.synth import (
    InvisibleChange,
    RenderSettings,
    SceneRejected,
    add_points_from_depth,
    count_renders,
    generate_pair,
    require_mitsuba,
)

SPLITS = ("calib", "test")
#: spawn_key[0] of each split's seed stream (fixed: changing it changes every pair of that split)
SPLIT_KEYS = {"calib": 0, "test": 1}
#: The documented seed of the project's suite (docs/data.md, BENCHMARKS.md).
DEFAULT_SUITE_SEED = 2026
CHANGE_TYPES = ("move", "add", "remove", "repaint", "retexture", "multi", "dense", "none", "relit")
NUISANCES = ("relight", "exposure", "trajectory")
#: Pair ``index % 12`` of every split gets this (change type, nuisances): both splits have the same composition,
#: and every split of >= 12 pairs covers every change type and nuisance. Indices >= 12 repeat the cycle.
SCHEDULE: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("move", ()),
    ("add", ()),
    ("remove", ()),
    ("repaint", ()),
    ("retexture", ()),
    ("multi", ()),
    ("none", ()),
    ("relit", ("relight",)),
    ("move", ("relight",)),
    ("multi", ("exposure",)),
    ("none", ("exposure", "trajectory")),
    ("remove", ("trajectory", "exposure")),
)
#: The ``dense`` schedule (module docstring): most objects change, with each nuisance in turn.
DENSE_SCHEDULE: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("dense", ()),
    ("dense", ("relight",)),
    ("dense", ("exposure",)),
    ("dense", ("trajectory",)),
)
#: The ``appearance`` schedule (module docstring): repaints and retextures, alone and under each nuisance, beside the
#: no-change pairs whose lighting or exposure changed (the false alarms an appearance threshold must not raise).
APPEARANCE_SCHEDULE: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("retexture", ()),
    ("repaint", ()),
    ("relit", ("relight",)),
    ("retexture", ("relight",)),
    ("repaint", ("exposure",)),
    ("none", ("exposure",)),
    ("retexture", ("exposure", "trajectory")),
    ("repaint", ("relight",)),
)
SCHEDULES = {"standard": SCHEDULE, "dense": DENSE_SCHEDULE, "appearance": APPEARANCE_SCHEDULE}
#: ``dense`` pairs make at least this many changes per object of the room (and at least 3).
DENSE_MIN_SHARE = 0.6
MAX_ATTEMPTS = 8


class SampleRejected(SceneRejected):
    """The sampled room cannot hold its pair's change type (raised by :func:`suite_pair`, before anything is rendered):
    no free spot to move or add an object, nothing of the material a repaint or retexture needs, a ``multi`` pair
    left with changes of one kind only. The next ``attempt`` samples another room, as for a scene the ray-cast
    pre-check rejects."""

PLACE_RADIUS = 0.6  # object centres lie within this radius of the room centre
TEXTURES = ("patches", "stripes", "dots", "cover", "checker")
METALS = ("Cu", "Au", "Al", "Ag", "Cr")
#: Metals a repaint never swaps for one another: their rendered colours are all but the same, so the "change" would
#: be invisible to any method. Measured (2026-12-25) with Mitsuba's own conductor data in the suite's variant: a GGX
#: sphere (alpha 0.1) under a uniform white environment gives linear RGB Cu (0.935, 0.609, 0.503), Au (0.950, 0.788,
#: 0.321), Al (0.911, 0.901, 0.902), Ag (0.958, 0.941, 0.890), Cr (0.673, 0.636, 0.673): Al and Ag differ by at most
#: 0.047 in a channel, every other two by 0.18 or more (tests/test_data_suite.py renders this again). Before this
#: rule the generator drew Al <-> Ag repaints: seed-2032 calib_03 and seed-2037 calib_05 hold one (BENCHMARKS.md).
LOOKALIKE_METALS = (frozenset({"Al", "Ag"}),)
SHAPES = ("box", "sphere", "cylinder", "rod", "flat", "panel")
SHAPE_P = (0.20, 0.17, 0.19, 0.14, 0.15, 0.15)
MATERIALS = ("diffuse textured", "diffuse", "glossy", "specular", "metal", "transparent")
MATERIAL_P = (0.28, 0.12, 0.16, 0.12, 0.16, 0.16)


def stream(seed: int, split: str, index: int, attempt: int = 0) -> np.random.SeedSequence:
    """The seed sequence of one pair (see the module docstring)."""
    if split not in SPLIT_KEYS:
        raise ValueError(f"unknown split {split!r}; choose from {', '.join(SPLITS)}")
    if index < 0 or attempt < 0:
        raise ValueError("index and attempt must be >= 0")
    return np.random.SeedSequence(entropy=int(seed), spawn_key=(SPLIT_KEYS[split], int(index), int(attempt)))


def _schedule(schedule: str) -> tuple[tuple[str, tuple[str, ...]], ...]:
    if schedule not in SCHEDULES:
        raise ValueError(f"unknown schedule {schedule!r}; choose from {', '.join(SCHEDULES)}")
    return SCHEDULES[schedule]


def pair_name(split: str, index: int, schedule: str = "standard") -> str:
    sch = _schedule(schedule)
    ct, _ = sch[index % len(sch)]
    return f"{split}_{index:02d}_{ct}"


# --------------------------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------------------------


def _u(rng: np.random.Generator, lo: float, hi: float, nd: int = 4) -> float:
    return round(float(rng.uniform(lo, hi)), nd)


def _colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """A saturated colour (linear reflectance): random hue, one strong and one weak channel."""
    h = rng.random() * 6.0
    i, f = int(h) % 6, h - int(h)
    hi, lo = float(rng.uniform(0.55, 0.85)), float(rng.uniform(0.03, 0.15))
    mid = lo + (hi - lo) * (f if i % 2 == 0 else 1 - f)
    c = [(hi, mid, lo), (mid, hi, lo), (lo, hi, mid), (lo, mid, hi), (mid, lo, hi), (hi, lo, mid)][i]
    return tuple(round(x, 4) for x in c)  # type: ignore[return-value]


def repaint_metals(metal: str) -> list[str]:
    """The metals a repaint of ``metal`` may choose: every other one but its look-alikes (:data:`LOOKALIKE_METALS`).
    For Cu, Au and Cr the list is the one the generator always used, so their repaints draw as before."""
    return [x for x in METALS if x != metal and frozenset({x, metal}) not in LOOKALIKE_METALS]


def _far_colour(rng: np.random.Generator, old: tuple[float, float, float]) -> tuple[float, float, float]:
    for _ in range(100):
        c = _colour(rng)
        if sum(abs(a - b) for a, b in zip(c, old)) > 0.6:
            return c
    return tuple(round(1.0 - x, 4) for x in old)  # type: ignore[return-value]


def _material(rng: np.random.Generator, label: str, tex_seed: int) -> S.Material:
    if label == "diffuse textured":
        return S.Material("diffuse", texture=str(rng.choice(TEXTURES)), texture_seed=tex_seed)
    if label == "diffuse":
        return S.Material("diffuse", color=_colour(rng))
    if label == "glossy":
        if rng.random() < 0.4:
            return S.Material("roughplastic", texture=str(rng.choice(TEXTURES)), texture_seed=tex_seed, alpha=_u(rng, 0.05, 0.25))
        return S.Material("roughplastic", color=_colour(rng), alpha=_u(rng, 0.05, 0.25))
    if label == "specular":
        return S.Material("plastic", color=_colour(rng))
    if label == "metal":
        return S.Material("roughconductor", metal=str(rng.choice(METALS)), alpha=_u(rng, 0.03, 0.2))
    if label == "transparent":
        return S.Material("dielectric", color=tuple(_u(rng, 0.8, 1.0) for _ in range(3)), ior=_u(rng, 1.45, 1.6))  # type: ignore[arg-type]
    raise ValueError(label)


def _object(rng: np.random.Generator, iid: int, shape: str | None = None) -> S.SceneObject:
    """One random object (id ``iid``). Sizes span thin rods (1.4-3 cm wide) and
    5 cm spheres (about 0.5-1 % of a 96x72 view at 1.2 m) to 30 cm boxes (5-10 %)."""
    shape = shape or str(rng.choice(SHAPES, p=SHAPE_P))
    label = str(rng.choice(MATERIALS, p=MATERIAL_P))
    mat = _material(rng, label, tex_seed=int(rng.integers(0, 2**31)))
    if shape == "box":
        kind, size = "box", (_u(rng, 0.08, 0.3), _u(rng, 0.08, 0.3), _u(rng, 0.07, 0.26))
    elif shape == "sphere":
        r = _u(rng, 0.05, 0.15)
        kind, size = "sphere", (r, r, 2 * r)
    elif shape == "cylinder":
        r = _u(rng, 0.04, 0.09)
        kind, size = "cylinder", (r, r, _u(rng, 0.08, 0.32))
    elif shape == "rod":
        r = _u(rng, 0.007, 0.015)
        kind, size = "rod", (r, r, _u(rng, 0.25, 0.5))
    elif shape == "flat":  # book, plate, tray: 0.8-3 cm thick
        kind, size = "box", (_u(rng, 0.14, 0.32), _u(rng, 0.12, 0.28), _u(rng, 0.008, 0.03))
    elif shape == "panel":  # a thin upright slab: sign, picture, cutting board on edge
        kind, size = "box", (_u(rng, 0.16, 0.34), _u(rng, 0.008, 0.02), _u(rng, 0.15, 0.34))
    else:
        raise ValueError(shape)
    yaw = 0.0 if kind == "sphere" else _u(rng, -90, 90, 2)
    tags = [shape, label] + (["thin"] if shape in ("rod", "panel") else []) + (["flat"] if shape == "flat" else [])
    name = f"{label.replace(' ', '_')}_{shape}_{iid}"
    return S.SceneObject(name, iid, kind, (0.0, 0.0), size, mat, yaw, ", ".join(tags))  # type: ignore[arg-type]


def _room(rng: np.random.Generator) -> S.Room:
    hx, hy, hz, th = _u(rng, 2.0, 2.5), _u(rng, 2.0, 2.5), _u(rng, 1.2, 2.4), 0.05
    walls = [("wall_east", (hx, 0.0), (th, 2 * hy, hz)), ("wall_west", (-hx, 0.0), (th, 2 * hy, hz)),
             ("wall_north", (0.0, hy), (2 * hx, th, hz)), ("wall_south", (0.0, -hy), (2 * hx, th, hz))]
    drop = int(rng.integers(0, 4)) if rng.random() < 0.35 else -1  # sometimes one wall is missing (sky shows)
    sup = [S.Support(n, iid, "wall", c, sz, S.Material("diffuse", texture="wall", texture_seed=int(rng.integers(0, 2**31))))
           for k, (iid, (n, c, sz)) in enumerate(zip(S.WALL_IDS, walls)) if k != drop]
    if rng.random() < 0.5:
        sup.append(S.Support("rug", S.RUG_ID, "rug", (_u(rng, -0.2, 0.2), _u(rng, -0.2, 0.2)), (_u(rng, 0.6, 1.3), _u(rng, 0.5, 1.0), 0.004),
                             S.Material("diffuse", texture=str(rng.choice(TEXTURES)), texture_seed=int(rng.integers(0, 2**31))), _u(rng, -90, 90, 2)))
    if rng.random() < 0.5:
        mat = (S.Material("diffuse", texture=str(rng.choice(TEXTURES)), texture_seed=int(rng.integers(0, 2**31))) if rng.random() < 0.5
               else S.Material("roughplastic", color=tuple(_u(rng, 0.2, 0.7) for _ in range(3)), alpha=0.2))  # type: ignore[arg-type]
        sup.append(S.Support("platform", S.PLATFORM_ID, "platform", (_u(rng, -0.15, 0.15), _u(rng, -0.15, 0.15)),
                             (_u(rng, 0.45, 0.7), _u(rng, 0.35, 0.6), _u(rng, 0.08, 0.3)), mat, _u(rng, -90, 90, 2)))
    return S.Room(sup)


def _lighting(rng: np.random.Generator, env_seed: int) -> S.Lighting:
    k = float(rng.uniform(0.85, 1.25))
    warm = float(rng.uniform(-0.12, 0.12))
    return S.Lighting(
        light_position=(_u(rng, -0.8, 0.8), _u(rng, -0.8, 0.8), _u(rng, 2.0, 2.4)),
        light_size=_u(rng, 0.7, 1.1),
        light_radiance=tuple(round(9.0 * k * (1 + warm * s), 4) for s in (1.0, 0.0, -1.0)),  # type: ignore[arg-type]
        env_rotation_deg=_u(rng, 0, 360, 2),
        env_scale=_u(rng, 0.7, 1.2),
        env_seed=env_seed,
    )


def _relight(rng: np.random.Generator, L: S.Lighting) -> S.Lighting:
    """A clearly different lighting: the light moves >= 0.5 m and changes colour, the sky rotates >= 60 deg."""
    for _ in range(100):
        pos = (_u(rng, -0.9, 0.9), _u(rng, -0.9, 0.9), _u(rng, 1.9, 2.4))
        if math.dist(pos[:2], L.light_position[:2]) >= 0.5:
            break
    k, warm = float(rng.uniform(0.7, 1.4)), float(rng.choice([-1, 1]) * rng.uniform(0.15, 0.3))
    return replace(L, light_position=pos, light_radiance=tuple(round(9.0 * k * (1 + warm * s), 4) for s in (1.0, 0.0, -1.0)),
                   env_rotation_deg=round((L.env_rotation_deg + float(rng.uniform(60, 300))) % 360, 2),
                   env_scale=_u(rng, 0.5, 1.3), env_tint=tuple(_u(rng, 0.8, 1.0) for _ in range(3)))  # type: ignore[arg-type]


def _orbit(rng: np.random.Generator, target_z: float, wide: bool = False) -> S.Orbit:
    if wide:
        r, h = _u(rng, 0.9, 1.6), _u(rng, 0.45, 1.3)
    else:
        r, h = _u(rng, 1.1, 1.4), _u(rng, 0.7, 0.95)
    return S.Orbit(phase_deg=_u(rng, 0, 360, 2), radius=r, height=h, radius_wobble=_u(rng, 0.04, 0.12),
                   height_wobble=_u(rng, 0.1, 0.25 if not wide else 0.15), radius_cycles=int(rng.integers(1, 4)),
                   height_cycles=int(rng.integers(1, 4)), target_jitter=0.04, target_z=round(target_z, 4))


def _footprint_radius(o: S.SceneObject) -> float:
    return o.footprint_radius


def _place(rng: np.random.Generator, r: float, placed: list[tuple[tuple[float, float], float]], platform: S.Support | None,
           avoid: tuple[float, float] | None = None, min_shift: float = 0.0) -> tuple[tuple[float, float], float] | None:
    """A free spot (x, y) and the height of what it stands on (the platform's top or the floor), or None."""
    for _ in range(3000):
        rad, ang = PLACE_RADIUS * math.sqrt(rng.random()), 2 * math.pi * rng.random()
        pos = (round(rad * math.cos(ang), 4), round(rad * math.sin(ang), 4))
        if avoid is not None and math.dist(pos, avoid) < min_shift:
            continue
        if not all(math.dist(pos, p) >= r + pr + 0.03 for p, pr in placed):
            continue
        base = 0.0
        if platform is not None:
            c, (sx, sy, sz), yaw = platform.center, platform.size, math.radians(platform.yaw_deg)
            dx, dy = pos[0] - c[0], pos[1] - c[1]
            lx, ly = math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy
            if abs(lx) <= sx / 2 - r - 0.01 and abs(ly) <= sy / 2 - r - 0.01:
                base = sz
            else:  # on the floor: the footprint must keep clear of the platform
                ex, ey = max(abs(lx) - sx / 2, 0.0), max(abs(ly) - sy / 2, 0.0)
                if math.hypot(ex, ey) < r + 0.02:
                    continue
        return pos, round(base, 4)
    return None


def _put(rng: np.random.Generator, o: S.SceneObject, state: S.SceneState, exclude: str | None = None,
         min_shift: float = 0.0) -> S.SceneObject | None:
    placed = [(p.position, p.footprint_radius) for p in state.objects if p.name not in (o.name, exclude)]
    spot = _place(rng, o.footprint_radius, placed, state.room.platform() if state.room else None,
                  avoid=o.position if min_shift > 0 else None, min_shift=min_shift)
    if spot is None:
        return None
    return replace(o, position=spot[0], base_z=spot[1])


def _mat_json(m: S.Material) -> dict:
    return asdict(m)


def suite_pair(seed: int, split: str, index: int, attempt: int = 0, schedule: str = "standard") -> S.PairSpec:
    """Pair ``index`` of ``split`` of the suite ``seed`` under ``schedule`` (no rendering; deterministic)."""
    sch = _schedule(schedule)
    ss = stream(seed, split, index, attempt)
    rng = np.random.default_rng(ss)
    pair_seed = int(ss.generate_state(1, dtype=np.uint32)[0] % (2**31 - 1))
    change_type, nuisances = sch[index % len(sch)]
    if index >= len(sch):  # later cycles: random nuisances on top of the schedule's change type
        nuisances = tuple(n for n in NUISANCES if rng.random() < 0.3 and not (change_type == "relit" and n == "relight"))
        if change_type == "relit":
            nuisances = ("relight", *nuisances)
    room = _room(rng)
    platform = room.platform()
    before = S.SceneState(objects=[], lighting=_lighting(rng, env_seed=pair_seed % 100_000), ground_seed=pair_seed % 100_000, room=room)
    n_obj = int(rng.integers(4, 8))
    next_id = S.FIRST_OBJECT_ID
    for k in range(40):
        if len(before.objects) >= n_obj:
            break
        # the first object is always thin or flat; the rest are drawn from every shape
        o = _object(rng, next_id, shape=str(rng.choice(("rod", "flat", "panel"))) if not before.objects else None)
        o = _put(rng, o, before)
        if o is not None:
            before.objects.append(o)
            next_id += 1
    if len(before.objects) < 3:
        raise SampleRejected(f"could not place 3 objects for {split}/{index} (seed {seed}, attempt {attempt})")
    after = copy.deepcopy(before)
    changes: list[S.Change] = []

    def pick(cond=lambda o: True, exclude: set[str] = set()) -> S.SceneObject | None:
        cands = [o for o in after.objects if cond(o) and o.name not in exclude]
        return cands[int(rng.integers(0, len(cands)))] if cands else None

    def do(op: str, used: set[str]) -> bool:
        nonlocal next_id
        if op == "move":
            o = pick(exclude=used)
            if o is None:
                return False
            new = _put(rng, o, after, min_shift=max(2 * o.footprint_radius + 0.05, 0.15))
            if new is None:
                return False
            new = replace(new, yaw_deg=o.yaw_deg if o.shape == "sphere" else round(o.yaw_deg + float(rng.uniform(-60, 60)), 2))
            after.objects[after.objects.index(o)] = new
            changes.append(S.Change(o.name, o.instance_id, "geometric", "move",
                                    {"before": {"position": list(o.position), "base_z": o.base_z, "yaw_deg": o.yaw_deg},
                                     "after": {"position": list(new.position), "base_z": new.base_z, "yaw_deg": new.yaw_deg}}))
        elif op == "add":
            o = _put(rng, _object(rng, next_id), after)
            if o is None:
                return False
            next_id += 1
            after.objects.append(o)
            changes.append(S.Change(o.name, o.instance_id, "geometric", "add", {"after": {"position": list(o.position), "base_z": o.base_z}}))
        elif op == "remove":
            o = pick(exclude=used)
            if o is None or len(after.objects) <= 2:
                return False
            after.objects.remove(o)
            changes.append(S.Change(o.name, o.instance_id, "geometric", "remove", {"before": {"position": list(o.position), "base_z": o.base_z}}))
        elif op in ("repaint", "retexture"):
            want_tex = op == "retexture"
            o = pick(lambda p: (p.material.texture is not None) == want_tex, used)
            if o is None:  # nothing of that kind: paint a textured object plain, or texture a plain diffuse/glossy one
                o = pick(lambda p: p.material.kind in ("diffuse", "roughplastic", "plastic"), used)
                if o is None:
                    return False
            m = o.material
            if op == "repaint":
                if m.kind == "roughconductor":
                    new_m = replace(m, metal=str(rng.choice(repaint_metals(m.metal))))
                elif m.kind == "dielectric":
                    new_m = replace(m, color=tuple(round(0.25 + 0.7 * x, 4) for x in _colour(rng)))  # type: ignore[arg-type]
                else:
                    new_m = replace(m, texture=None, color=_far_colour(rng, m.color))
            else:
                if m.texture is not None and rng.random() < 0.5:
                    new_m = replace(m, texture_seed=int(rng.integers(0, 2**31)))
                else:
                    new_m = replace(m, kind=m.kind if m.kind in ("diffuse", "roughplastic") else "diffuse",
                                    texture=str(rng.choice([t for t in TEXTURES if t != m.texture])), texture_seed=int(rng.integers(0, 2**31)))
            after.objects[after.objects.index(o)] = replace(o, material=new_m)
            changes.append(S.Change(o.name, o.instance_id, "appearance", op, {"before": _mat_json(m), "after": _mat_json(new_m)}))
        else:
            raise ValueError(op)
        used.add(changes[-1].object)
        return True

    used: set[str] = set()
    if change_type in ("move", "add", "remove", "repaint", "retexture"):
        if not do(change_type, used):
            raise SampleRejected(f"{split}/{index}: could not apply '{change_type}' (seed {seed}, attempt {attempt})")
    elif change_type == "multi":
        n = int(rng.integers(2, 4))
        ops = [str(rng.choice(["move", "add", "remove"])), str(rng.choice(["repaint", "retexture"]))]
        ops += [str(rng.choice(["move", "add", "remove", "repaint", "retexture"])) for _ in range(n - 2)]
        for op in ops:
            do(op, used)
        if len({c.kind for c in changes}) < 2:
            raise SampleRejected(f"{split}/{index}: 'multi' needs a geometric and an appearance change (seed {seed}, attempt {attempt})")
    elif change_type == "dense":  # most objects change (module docstring); an add counts as one more changed object
        n_before = len(after.objects)
        want = max(3, math.ceil(DENSE_MIN_SHARE * n_before))
        ops = [str(rng.choice(["move", "remove"])), str(rng.choice(["repaint", "retexture"]))]
        ops += [str(rng.choice(["move", "add", "remove", "repaint", "retexture"])) for _ in range(want - 2)]
        for op in ops:
            do(op, used)
        for _ in range(4 * n_before):  # an op can fail (no free spot, nothing of that material): draw others
            if len(changes) >= want:
                break
            do(str(rng.choice(["move", "repaint", "retexture"])), used)
        if len({c.kind for c in changes}) < 2 or len(changes) < want:
            raise SampleRejected(f"{split}/{index}: 'dense' made {len(changes)} of {want} changes (seed {seed}, attempt {attempt})")
    if "relight" in nuisances:
        after.lighting = _relight(rng, before.lighting)
    if "exposure" in nuisances:
        after.exposure = _u(rng, 0.55, 0.75) if rng.random() < 0.5 else _u(rng, 1.3, 1.6)
    tz = 0.08 + (0.5 * platform.size[2] if platform is not None else 0.0)
    ob = _orbit(rng, tz)
    oa = _orbit(rng, tz)
    if "trajectory" in nuisances:
        for _ in range(100):
            oa = _orbit(rng, tz, wide=True)
            if abs(oa.height - ob.height) >= 0.25 or not (0.8 <= oa.radius / ob.radius <= 1.25):
                break
    kinds = {c.kind for c in changes}
    kind = "mixed" if len(kinds) == 2 else (kinds.pop() if kinds else ("lighting" if "relight" in nuisances else "none"))
    desc = "; ".join(f"{c.op} {c.object}" for c in changes) or "no change"
    notes = f"suite pair {split}/{index} (seed {seed}, attempt {attempt}): {desc}" + (f"; nuisances: {', '.join(nuisances)}" if nuisances else "")
    return S.PairSpec(name=pair_name(split, index, schedule), kind=kind, notes=notes, before=before, after=after, changes=changes,
                      seed=pair_seed, orbits=(ob, oa), change_type=change_type, nuisances=list(nuisances))


def spec_json(spec: S.PairSpec) -> str:
    """Canonical JSON of a spec (sorted keys): equal strings <=> equal specs."""
    return json.dumps(asdict(spec), sort_keys=True)


def spec_digest(spec: S.PairSpec) -> str:
    return hashlib.sha256(spec_json(spec).encode()).hexdigest()[:16]


def first_pair(seed: int, split: str, index: int, schedule: str = "standard") -> tuple[int, S.PairSpec]:
    """``(attempt, spec)`` of pair ``index``: the first attempt whose room holds its change type (:func:`suite_pair`
    raises :class:`SampleRejected` for the others; nothing is rendered). Raises RuntimeError after MAX_ATTEMPTS."""
    for attempt in range(MAX_ATTEMPTS):
        try:
            return attempt, suite_pair(seed, split, index, attempt, schedule)
        except SampleRejected:
            continue
    raise RuntimeError(f"{split}/{pair_name(split, index, schedule)}: {MAX_ATTEMPTS} sampled scenes rejected; try another --seed")


def split_specs(seed: int, split: str, n: int, schedule: str = "standard") -> list[S.PairSpec]:
    """The first ``n`` pairs of a split, each at its first attempt that samples (:func:`first_pair`; what the
    generator renders unless the ray-cast pre-check rejects one)."""
    return [first_pair(seed, split, i, schedule)[1] for i in range(n)]


# --------------------------------------------------------------------------------------------------------------
# Rendering a suite
# --------------------------------------------------------------------------------------------------------------

MANIFEST = "suite.json"
SUITE_FORMAT = "plenoci-ns synthetic suite v1"


def suite_settings():
    """The suite's CPU preset: 96x72, 64 spp, path depth 6, 32 before + 30 after views (6 test views)."""
    return RenderSettings(width=96, height=72, spp=64, max_depth=6, n_before=32, n_after=30)


def _entry(spec: S.PairSpec, split: str, index: int, attempt: int, info: dict) -> dict:
    rec = info["instance_record"]
    stats = info["instance_stats"]

    def frac(cap: str, iid: int) -> float | None:
        s = stats[cap].get(str(iid))
        return s["median_fraction"] if s else None

    objects = []
    for k in rec["object_ids"]:
        r = rec["instances"][str(k)]
        objects.append({"id": k, "name": r["name"], "shape": r["shape"], "category": r["category"], "material": r["material"],
                        "in_before": r["in_before"], "in_after": r["in_after"], "changes": r["changes"],
                        "median_fraction_before": frac("before", k), "median_fraction_after": frac("after", k)})
    return {
        "name": spec.name, "split": split, "index": index, "attempt": attempt, "path": f"{split}/{spec.name}",
        "change_type": spec.change_type, "kind": spec.kind, "nuisances": list(spec.nuisances),
        "changes": [{"object": c.object, "instance_id": c.instance_id, "kind": c.kind, "op": c.op} for c in spec.changes],
        "objects": objects,
        "supports": [{"id": int(k), "name": v["name"], "role": v["role"]} for k, v in rec["instances"].items() if v["role"] in ("background", "support")],
        "exposure_after": spec.after.exposure, "pair_seed": spec.seed, "spec_digest": spec_digest(spec),
        "test_views": sorted(info["ground_truth"]["per_view"]),
        "changed_fraction_mean": round(float(np.mean([v["changed_fraction"] for v in info["ground_truth"]["per_view"].values()])), 5),
        "render_seconds": info["render"]["seconds"]["total"],
    }


def generate_suite(out, seed: int = DEFAULT_SUITE_SEED, counts: dict[str, int] | None = None, settings=None,
                   overwrite: bool = False, resume: bool = False, progress=None, log=print,
                   schedule: str = "standard") -> dict:
    """Render a suite into ``out``: ``<out>/<split>/<pair>/`` (scene-pair layout) and ``<out>/suite.json``, its pairs
    drawn under ``schedule`` (module docstring).

    Each pair is written atomically (temporary sibling, moved into place when complete); ``suite.json`` is written
    last, so a folder without it is an unfinished suite: ``resume=True`` keeps its finished pairs (same spec digest
    and render settings) and renders the rest. An existing ``out`` is refused unless ``overwrite`` (deleted first) or
    ``resume``. Returns the manifest.
    """
    out = Path(out)
    counts = dict(counts if counts is not None else {"calib": 12, "test": 12})
    for sp, n in counts.items():
        if sp not in SPLITS or n < 0:
            raise ValueError(f"bad split count {sp}={n}; splits are {', '.join(SPLITS)}")
    sch = _schedule(schedule)
    st = settings or suite_settings()
    st.validate()
    if out.exists() and not (overwrite or resume):
        raise FileExistsError(f"{out} already exists; pass --overwrite to replace it, --resume to finish an interrupted "
                              "suite, or choose another output folder")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder")
    if resume and (out / MANIFEST).is_file():
        raise FileExistsError(f"{out / MANIFEST} exists: this suite is complete; --resume only finishes interrupted suites")
    require_mitsuba()
    if overwrite and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    settings_json = {k: v for k, v in asdict(st).items()}
    tick = progress or (lambda n: None)
    t0 = time.time()
    entries: dict[str, list[dict]] = {sp: [] for sp in counts}
    for sp, n in counts.items():
        for i in range(n):
            pdir = out / sp / pair_name(sp, i, schedule)
            if resume and (pdir / "pair.json").is_file():
                old = json.loads((pdir / "pair.json").read_text()).get("suite", {})
                spec = suite_pair(seed, sp, i, int(old.get("attempt", 0)), schedule)
                if old.get("spec_digest") == spec_digest(spec) and old.get("settings") == settings_json:
                    info = json.loads((pdir / "pair.json").read_text())
                    entries[sp].append(_entry(spec, sp, i, int(old["attempt"]), info))
                    tick(count_renders(spec, st))
                    log(f"  {sp}/{spec.name}: kept (finished earlier)")
                    continue
                raise FileExistsError(f"{pdir}: was rendered with another spec or settings; remove it or use --overwrite")
            for attempt in range(MAX_ATTEMPTS):
                try:
                    spec = suite_pair(seed, sp, i, attempt, schedule)
                except SampleRejected as e:
                    log(f"  {sp}/{pair_name(sp, i, schedule)}: attempt {attempt} rejected when sampled ({e}); resampling")
                    continue
                t = time.time()
                try:
                    with AtomicOutputDir(pdir, overwrite=False) as tmp:
                        info = generate_pair(spec, st, tmp, progress=tick)
                        info["suite"] = {"seed": seed, "split": sp, "index": i, "attempt": attempt, "spec_digest": spec_digest(spec),
                                         "settings": settings_json, "stream": f"SeedSequence(entropy={seed}, spawn_key=({SPLIT_KEYS[sp]}, {i}, {attempt}))"}
                        (tmp / "pair.json").write_text(json.dumps(info, indent=2) + "\n")
                except (InvisibleChange, SceneRejected) as e:
                    log(f"  {sp}/{spec.name}: attempt {attempt} rejected before rendering ({e}); resampling")
                    continue
                entries[sp].append(_entry(spec, sp, i, attempt, info))
                log(f"  {sp}/{spec.name}: {time.time() - t:.1f} s ({spec.notes})")
                break
            else:
                raise RuntimeError(f"{sp}/{pair_name(sp, i, schedule)}: {MAX_ATTEMPTS} sampled scenes rejected; try another --seed")
    manifest = {
        "format": SUITE_FORMAT,
        "generator": "ns-plenoci-synth --suite (plenoci_ns.data.synth_suite)",
        "seed": seed,
        "splits": {sp: {"stream": f"SeedSequence(entropy={seed}, spawn_key=({SPLIT_KEYS[sp]}, index, attempt))",
                        "n_pairs": len(entries[sp]), "pairs": entries[sp]} for sp in counts},
        "render": settings_json,
        "change_types": [ct for ct in CHANGE_TYPES if any(ct == c for c, _ in sch)],
        "nuisances": list(NUISANCES),
        "schedule_name": schedule,
        "schedule": [list(x) for x in sch],
        "seconds": round(time.time() - t0, 1),
    }
    (out / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    return manifest


def add_suite_points(out, n: int, overwrite: bool = False, log=print) -> dict:
    """Give every pair of a finished suite ``sparse_pc.ply`` point clouds afterwards (see
    :func:`plenoci_ns.data.synth.add_points_from_depth`; seeded by each pair's seed) and record it in the manifest."""
    out = Path(out)
    suite = validate_suite(out, list(json.loads((out / MANIFEST).read_text())["splits"]))
    for sp in suite.pairs(list(suite.manifest["splits"])):
        add_points_from_depth(sp.path, n, seed=int(sp.entry["pair_seed"]), overwrite=overwrite)
        log(f"  {sp.split}/{sp.name}: {n} points")
    man = dict(suite.manifest)
    man["render"] = dict(man["render"], points=n)
    man["points"] = (f"sparse_pc.ply per capture: {n} points back-projected from the depth PNGs of the train views "
                     "(ground truth standing in for SfM points), added after rendering with --add-points")
    (out / MANIFEST).write_text(json.dumps(man, indent=2) + "\n")
    return man
