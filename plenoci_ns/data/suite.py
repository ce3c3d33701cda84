"""A benchmark suite on disk (what ``ns-plenoci-synth --suite`` writes): validation, loading, ground-truth instances.

Layout::

    <suite>/suite.json                  manifest: seed, splits, per pair change type, nuisances, changes, objects
    <suite>/<split>/<pair>/             one scene pair (../shared/spec/scene-pair-format.md), split = calib | test
        before/, after/                 transforms.json, images/, depth/, instance/ (+ after/change/ for test views)
        pair.json                       incl. "instance_record" (see :func:`load_instance_record`)

:func:`validate_suite` checks everything a benchmark needs before any training starts and raises
:class:`SuiteError` with a one-line message naming the pair. Dependency-light (numpy, OpenCV, Pillow).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from PIL import Image

from plenoci_ns.data.scene_pair import ScenePair, ScenePairError, read_change_mask, split_of

MANIFEST = "suite.json"
SPLITS = ("calib", "test")


class SuiteError(ScenePairError):
    """Bad suite input; the one-line message names the suite, the pair and the fix."""


@dataclass(frozen=True)
class SuitePair:
    """One pair of a suite: ``split``, ``name``, its folder and its manifest entry."""

    split: str
    name: str
    path: Path
    entry: dict = field(repr=False, compare=False)

    @property
    def change_type(self) -> str:
        return self.entry["change_type"]

    @property
    def nuisances(self) -> list[str]:
        return list(self.entry.get("nuisances", []))

    @property
    def has_change(self) -> bool:
        return bool(self.entry.get("changes"))


@dataclass(frozen=True)
class Suite:
    root: Path
    manifest: dict = field(repr=False, compare=False)

    def pairs(self, split: str | Sequence[str] = SPLITS) -> list[SuitePair]:
        splits = [split] if isinstance(split, str) else list(split)
        out = []
        for sp in splits:
            for e in self.manifest["splits"].get(sp, {}).get("pairs", []):
                out.append(SuitePair(sp, e["name"], self.root / sp / e["name"], e))
        return out


def _err(root: Path, where: str, msg: str) -> SuiteError:
    return SuiteError(f"suite {root}: {where}: {msg}")


def load_manifest(root: str | os.PathLike) -> dict:
    root = Path(root)
    if not root.is_dir():
        raise SuiteError(f"suite {root}: not a folder; generate one with `ns-plenoci-synth --suite --output-dir {root}`")
    mp = root / MANIFEST
    if not mp.is_file():
        raise SuiteError(f"suite {root}: no {MANIFEST} (not a suite, or its generation did not finish: "
                         f"`ns-plenoci-synth --suite --resume --output-dir {root}`)")
    try:
        man = json.loads(mp.read_text())
    except json.JSONDecodeError as e:
        raise SuiteError(f"suite {root}: {MANIFEST} is not valid JSON ({e}); regenerate the suite") from e
    if not isinstance(man, dict) or not isinstance(man.get("splits"), dict) or "render" not in man:
        raise SuiteError(f"suite {root}: {MANIFEST} has no 'splits'/'render'; it was not written by ns-plenoci-synth --suite")
    return man


def _image_size(path: Path) -> tuple[int, int]:
    with Image.open(path) as im:
        return im.size  # (w, h), header only


def _check_pair(root: Path, sp: SuitePair, render: dict) -> None:
    where = f"pair {sp.split}/{sp.name}"
    if not sp.path.is_dir():
        raise _err(root, where, f"missing (listed in {MANIFEST}, no folder {sp.path}); regenerate the suite or restore the pair")
    pair = ScenePair(sp.path)
    try:
        pair.validate(check_images=True)
        tb, ta = pair.transforms("before"), pair.transforms("after")
    except ScenePairError as e:
        raise _err(root, where, str(e)) from e
    W, H = int(render["width"]), int(render["height"])
    for cap, t in (("before", tb), ("after", ta)):
        wh = (int(t["w"]), int(t["h"]))
        if wh != (W, H):
            raise _err(root, where, f"mismatched resolution: {cap}/transforms.json says {wh[0]}x{wh[1]}, {MANIFEST} {W}x{H}")
        n_want = int(render["n_before" if cap == "before" else "n_after"])
        if len(t["frames"]) != n_want:
            raise _err(root, where, f"mismatched frames: {cap}/transforms.json has {len(t['frames'])} frames, {MANIFEST} says {n_want}")
        for fr in t["frames"]:
            for key in ("file_path", "instance_path"):
                if key not in fr:
                    raise _err(root, where, f"{cap} frame {fr['file_path']} has no '{key}' (ground-truth instance map); regenerate the pair")
                p = sp.path / cap / fr[key]
                if not p.is_file():
                    raise _err(root, where, f"{cap}/{fr[key]} not found (no ground truth); regenerate the pair")
                if _image_size(p) != (W, H):
                    raise _err(root, where, f"mismatched resolution: {cap}/{fr[key]} is {'x'.join(map(str, _image_size(p)))}, expected {W}x{H}")
    _, test = split_of(ta, sp.path / "after")
    stems = [Path(t).stem for t in test]
    want = list(sp.entry.get("test_views", stems))
    if stems != want:
        raise _err(root, where, f"mismatched frames: after/ test views {stems[:4]}... differ from {MANIFEST}'s {want[:4]}...")
    for stem in stems:
        mp = pair.change_mask_path(stem)
        if not mp.is_file():
            raise _err(root, where, f"no ground truth: change mask {mp.relative_to(sp.path)} of test view {stem} is missing; regenerate the pair")
        try:
            m = read_change_mask(mp)
        except ScenePairError as e:
            raise _err(root, where, str(e)) from e
        if m.shape != (H, W):
            raise _err(root, where, f"mismatched resolution: change mask {mp.relative_to(sp.path)} is {m.shape[1]}x{m.shape[0]}, expected {W}x{H}")
        if not sp.has_change and bool(np.isin(m, (1, 2)).any()):
            raise _err(root, where, f"change mask {mp.relative_to(sp.path)} labels change but {MANIFEST} lists no change")
    info = pair.info()
    if "instance_record" not in info:
        raise _err(root, where, "pair.json has no 'instance_record' (which ids are objects / background); regenerate the pair")


def validate_suite(root: str | os.PathLike, splits: str | Sequence[str] = SPLITS) -> Suite:
    """Check a suite before any training: manifest, every listed pair present, both captures valid, resolutions and
    frame counts as in the manifest, ground truth (change masks of every after test view, instance maps of every
    frame, the instance record) present. No pair folder may be missing from the manifest. Raises :class:`SuiteError`.
    """
    root = Path(root)
    man = load_manifest(root)
    splits = [splits] if isinstance(splits, str) else list(splits)
    for sp in splits:
        if sp not in SPLITS:
            raise SuiteError(f"suite {root}: unknown split {sp!r}; choose from {', '.join(SPLITS)}")
        if sp not in man["splits"]:
            raise SuiteError(f"suite {root}: {MANIFEST} has no split '{sp}' (has: {', '.join(man['splits']) or 'none'})")
    suite = Suite(root, man)
    for sp in splits:
        pairs = suite.pairs(sp)
        if not pairs:
            if man["splits"][sp].get("n_pairs", None) == 0:  # generated empty on purpose (--n-test 0): nothing to check
                continue
            raise SuiteError(f"suite {root}: split '{sp}' lists no pairs")
        listed = {p.name for p in pairs}
        if len(listed) != len(pairs):
            raise SuiteError(f"suite {root}: split '{sp}' lists a pair twice in {MANIFEST}")
        if (root / sp).is_dir():
            extra = sorted(d.name for d in (root / sp).iterdir() if d.is_dir() and not d.name.startswith(".") and d.name not in listed)
            if extra:
                raise _err(root, f"pair {sp}/{extra[0]}", f"folder not listed in {MANIFEST}; remove it or regenerate the suite")
        for p in pairs:
            _check_pair(root, p, man["render"])
    return suite


# --------------------------------------------------------------------------------------------------------------
# Ground-truth instances
# --------------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InstanceRecord:
    """Which instance ids of a pair's ``instance_path`` maps are what (``pair.json["instance_record"]``).

    ``object_ids``: every object of either capture (an object keeps its id in both; an added one is only in after,
    a removed one only in before). ``background_ids``: floor and walls; ``support_ids``: rug and platform (surfaces
    objects stand on); ``environment_id``: 0, no surface. ``changes``: id -> [(kind, op)], e.g.
    ``{12: [("geometric", "move")]}``; unchanged objects are absent. ``names``: id -> name; ``roles``: id ->
    "object" | "background" | "support" | "environment"; ``in_before`` / ``in_after``: object ids present there.
    """

    object_ids: tuple[int, ...]
    background_ids: tuple[int, ...]
    support_ids: tuple[int, ...]
    environment_id: int
    changes: dict[int, tuple[tuple[str, str], ...]]
    names: dict[int, str]
    roles: dict[int, str]
    in_before: frozenset[int]
    in_after: frozenset[int]

    @property
    def non_object_ids(self) -> tuple[int, ...]:
        """Environment, background and support ids: these may share one instance; objects must not be merged in."""
        return tuple(sorted({self.environment_id, *self.background_ids, *self.support_ids}))


def load_instance_record(pair_dir: str | os.PathLike) -> InstanceRecord:
    pj = Path(pair_dir) / "pair.json"
    if not pj.is_file():
        raise ScenePairError(f"{pj}: not found; only synthetic pairs (ns-plenoci-synth) carry ground-truth instances")
    info = json.loads(pj.read_text())
    rec = info.get("instance_record")
    if rec is None:
        raise ScenePairError(f"{pj}: no 'instance_record'; regenerate the pair with this version of ns-plenoci-synth")
    inst = {int(k): v for k, v in rec["instances"].items()}
    return InstanceRecord(
        object_ids=tuple(rec["object_ids"]),
        background_ids=tuple(rec["background_ids"]),
        support_ids=tuple(rec["support_ids"]),
        environment_id=int(rec["environment_id"]),
        changes={k: tuple((c["kind"], c["op"]) for c in v.get("changes", [])) for k, v in inst.items() if v.get("changes")},
        names={k: v["name"] for k, v in inst.items()},
        roles={k: v["role"] for k, v in inst.items()},
        in_before=frozenset(k for k, v in inst.items() if v["role"] == "object" and v["in_before"]),
        in_after=frozenset(k for k, v in inst.items() if v["role"] == "object" and v["in_after"]),
    )


def read_instance_map(path: str | os.PathLike) -> np.ndarray:
    """A ground-truth instance map (uint8 or uint16 PNG of instance ids) as an integer array [H, W]."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise ScenePairError(f"{path}: instance map not found or unreadable")
    if m.ndim != 2 or m.dtype not in (np.uint8, np.uint16):
        raise ScenePairError(f"{path}: instance map must be single-channel uint8/uint16, got shape {m.shape} dtype {m.dtype}")
    return m


def instance_maps(pair_dir: str | os.PathLike, capture: str) -> Iterator[tuple[str, np.ndarray, np.ndarray]]:
    """(stem, camera-to-world 4x4 OpenGL, instance map) for every frame of ``capture`` ("before" or "after")."""
    pair = ScenePair(Path(pair_dir))
    meta = pair.transforms(capture)
    for fr in meta["frames"]:
        if "instance_path" not in fr:
            raise ScenePairError(f"{pair.root / capture / 'transforms.json'}: frame {fr['file_path']} has no instance_path")
        yield Path(fr["file_path"]).stem, np.asarray(fr["transform_matrix"], float), read_instance_map(pair.root / capture / fr["instance_path"])


def pair_summary(sp: SuitePair) -> dict[str, Any]:
    """A short row for tables: split, name, change type, nuisances, changed objects."""
    return {"split": sp.split, "pair": sp.name, "change_type": sp.change_type, "nuisances": sp.nuisances,
            "changes": [f"{c['op']} {c['object']}" for c in sp.entry.get("changes", [])]}
