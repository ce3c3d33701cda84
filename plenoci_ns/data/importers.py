"""Importers from public scene-change layouts into the scene-pair layout.

PASLCD (Galappaththige et al., CVPR 2025; the MV3DCD release), one folder per scene and pre-change instance::

    PASLCD/<Scene>/Instance_<k>/images/        pre-change images and post-change images ('test' in the name)
    PASLCD/<Scene>/Instance_<k>/sparse/0/      one COLMAP model over both (cameras, images, points3D; .bin or .txt)
    PASLCD/<Scene>/Instance_<k>/gt_mask/       binary masks of the post-change images, named by image stem

Instance_1 has the same lighting as the post-change images, Instance_2 different lighting.

CL-Splats real scenes (Ackermann et al., ICCV 2025)::

    <scene>/images/day_<N>_<name>.<ext>        all timesteps, timestep N from the name prefix
    <scene>/sparse/0/                          one COLMAP model over all timesteps

CL-Splats ships no change masks; ``masks_dir`` may name a folder of binary masks (by after-image stem).

Both write: undistorted PNGs, two transforms.json in the model's one world frame, the every-5th split of after/,
change/<stem>.png for after views with a mask (binary masks become 1 = changed; the published masks do not tell
geometric from appearance change, pair.json says so), sparse_pc.ply per capture, pair.json.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Callable

from plenoci_ns.data.colmap_utils import CaptureView, write_colmap_capture
from plenoci_ns.data.scene_pair import AtomicOutputDir, ScenePairError, check_output_dir, default_split, write_pair_json

MASK_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_DAY = re.compile(r"^day_(\d+)_")


def _read_model(scene: Path):
    import pycolmap  # deferred: pycolmap is heavy and only reading a COLMAP model needs it

    sparse = scene / "sparse" / "0"
    if not sparse.is_dir():
        alt = scene / "sparse"
        if (alt / "cameras.bin").is_file() or (alt / "cameras.txt").is_file():
            sparse = alt
        else:
            raise ScenePairError(f"{scene}: no COLMAP model at sparse/0 (cameras, images, points3D as .bin or .txt)")
    for stem in ("cameras", "images", "points3D"):
        if not ((sparse / f"{stem}.bin").is_file() or (sparse / f"{stem}.txt").is_file()):
            raise ScenePairError(f"{sparse}: {stem}.bin / {stem}.txt missing; this is not a complete COLMAP model")
    try:
        rec = pycolmap.Reconstruction(sparse)
    except Exception as e:  # noqa: BLE001 - pycolmap raises plain RuntimeErrors
        raise ScenePairError(f"{sparse}: pycolmap cannot read this COLMAP model ({e})") from e
    if rec.num_reg_images() == 0:
        raise ScenePairError(f"{sparse}: the COLMAP model has no registered images")
    return rec, sparse


def _source(images_dir: Path, colmap_name: str) -> Path:
    p = images_dir / colmap_name
    if p.is_file():
        return p
    alt = images_dir / Path(colmap_name).name
    if alt.is_file():
        return alt
    raise ScenePairError(f"{images_dir}: image '{colmap_name}' of the COLMAP model is missing; restore it or re-run COLMAP")


def _mask_index(folder: Path) -> dict[str, Path]:
    if not folder.is_dir():
        raise ScenePairError(f"{folder}: mask folder not found")
    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.suffix.lower() in MASK_SUFFIXES:
            if p.stem in out:
                raise ScenePairError(f"{folder}: two masks share the stem '{p.stem}' ({out[p.stem].name}, {p.name})")
            out[p.stem] = p
    return out


def _write_pair(rec, groups: dict[str, list[CaptureView]], out: Path, overwrite: bool, info: dict) -> Path:
    for cap in ("before", "after"):
        if len(groups[cap]) < 2:
            raise ScenePairError(f"{info.get('source')}: the {cap} capture has {len(groups[cap])} registered image(s); need at least 2")
    _, test = default_split([f"images/{v.stem}.png" for v in groups["after"]])
    test_stems = {Path(t).stem for t in test}
    with_mask = {v.stem for v in groups["after"] if v.gt_mask is not None}
    if with_mask and not test_stems <= with_mask:
        missing = sorted(test_stems - with_mask)
        raise ScenePairError(f"{info.get('source')}: no ground-truth mask for the evaluation view(s) {missing[:5]}; every after test view needs one")
    with AtomicOutputDir(out, overwrite) as tmp:
        res_b = write_colmap_capture(rec, groups["before"], tmp / "before", split=False)
        res_a = write_colmap_capture(rec, groups["after"], tmp / "after", split=True)
        info = dict(info)
        info["counts"] = {"before": len(groups["before"]), "after": len(groups["after"]), "after_test": len(test_stems), "after_masks": len(with_mask)}
        if res_a["masks_resized"]:
            info["masks_resized_to_image_size"] = res_a["masks_resized"]
        info["world"] = "COLMAP model frame of the source; transform_matrix is camera-to-world, OpenGL axes"
        write_pair_json(tmp, info)
    return out


def import_paslcd(scene: Path, out: Path, instance: int | None = None, overwrite: bool = False, name: str | None = None,
                  log: Callable[[str], None] = lambda m: None) -> Path:
    """Import one PASLCD scene instance (``.../<Scene>/Instance_<k>`` or ``.../<Scene>`` with ``instance``)."""
    scene = Path(scene)
    if instance is not None:
        scene = scene / f"Instance_{instance}"
    if not scene.is_dir():
        raise ScenePairError(f"{scene}: not found")
    if not (scene / "images").is_dir():
        inst = sorted(p.name for p in scene.glob("Instance_*") if p.is_dir())
        hint = f"; it has {', '.join(inst)}: pass --instance 1 or 2 (1: same lighting as after, 2: different)" if inst else ""
        raise ScenePairError(f"{scene}: no images/ folder; expected a PASLCD scene instance (images/, sparse/0, gt_mask/){hint}")
    check_output_dir(out, overwrite)
    rec, sparse = _read_model(scene)
    masks = _mask_index(scene / "gt_mask") if (scene / "gt_mask").is_dir() else {}
    if not masks:
        raise ScenePairError(f"{scene}: gt_mask/ is missing or empty; PASLCD scenes carry binary masks of the post-change images")
    groups: dict[str, list[CaptureView]] = {"before": [], "after": []}
    for iid in sorted(rec.reg_image_ids()):
        im = rec.images[iid]
        stem = Path(im.name).stem
        src = _source(scene / "images", im.name)
        if "test" in stem:
            groups["after"].append(CaptureView(im, src, stem, masks.get(stem)))
        else:
            groups["before"].append(CaptureView(im, src, stem))
    unused = sorted(set(masks) - {v.stem for v in groups["after"]})
    if unused:
        log(f"warning: {len(unused)} mask(s) in gt_mask/ match no registered post-change image, e.g. {unused[:3]}")
    disk = {p.stem for p in (scene / "images").iterdir() if p.is_file()}
    unreg = sorted(disk - {Path(rec.images[i].name).stem for i in rec.reg_image_ids()})
    if unreg:
        log(f"warning: {len(unreg)} image(s) in images/ are not in the COLMAP model and are skipped, e.g. {unreg[:3]}")
    log(f"PASLCD {scene}: {len(groups['before'])} pre-change, {len(groups['after'])} post-change images, {len(masks)} masks")
    inst_name = scene.name
    info = {
        "name": name or f"{scene.parent.name}_{inst_name}",
        "notes": f"PASLCD {scene.parent.name} {inst_name}" + (" (pre-change lighting differs from post-change)" if inst_name == "Instance_2" else ""),
        "source": str(scene.resolve()),
        "source_layout": "PASLCD (images/, sparse/0, gt_mask/; post-change images have 'test' in their names)",
        "change_classes": "binary: 1 marks changed pixels of any kind (PASLCD masks do not tell geometric from appearance); score with binary metrics",
        "skipped_unregistered_images": unreg,
    }
    return _write_pair(rec, groups, out, overwrite, info)


def import_clsplats(scene: Path, out: Path, before_day: int = 0, after_day: int | None = None, masks_dir: Path | None = None,
                    overwrite: bool = False, name: str | None = None, log: Callable[[str], None] = lambda m: None) -> Path:
    """Import a CL-Splats real scene: ``before_day`` vs ``after_day`` (default: the next timestep after ``before_day``)."""
    scene = Path(scene)
    if not (scene / "images").is_dir():
        raise ScenePairError(f"{scene}: no images/ folder; expected a CL-Splats scene (images/day_<N>_*.jpg, sparse/0)")
    check_output_dir(out, overwrite)
    rec, sparse = _read_model(scene)
    days: dict[int, list] = {}
    bad = []
    for iid in sorted(rec.reg_image_ids()):
        im = rec.images[iid]
        m = _DAY.match(Path(im.name).name)
        if not m:
            bad.append(im.name)
            continue
        days.setdefault(int(m.group(1)), []).append(im)
    if bad:
        raise ScenePairError(f"{sparse}: {len(bad)} image name(s) lack the 'day_<N>_' timestep prefix, e.g. {bad[:3]}; rename them (CL-Splats layout)")
    present = sorted(days)
    if before_day not in days:
        raise ScenePairError(f"{scene}: no images of day {before_day}; timesteps present: {present}")
    if after_day is None:
        later = [d for d in present if d > before_day]
        if not later:
            raise ScenePairError(f"{scene}: no timestep after day {before_day}; timesteps present: {present}")
        after_day = later[0]
    if after_day not in days or after_day == before_day:
        raise ScenePairError(f"{scene}: bad after day {after_day}; timesteps present: {present}")
    masks = _mask_index(Path(masks_dir)) if masks_dir is not None else {}
    groups = {
        "before": [CaptureView(im, _source(scene / "images", im.name), Path(im.name).stem) for im in days[before_day]],
        "after": [CaptureView(im, _source(scene / "images", im.name), Path(im.name).stem, masks.get(Path(im.name).stem)) for im in days[after_day]],
    }
    if masks_dir is not None and not any(v.gt_mask for v in groups["after"]):
        raise ScenePairError(f"{masks_dir}: no mask is named like an image of day {after_day} (e.g. {groups['after'][0].stem}.png)")
    log(f"CL-Splats {scene}: day {before_day} ({len(groups['before'])} images) -> day {after_day} ({len(groups['after'])} images)")
    info = {
        "name": name or f"{scene.name}_day{before_day}_day{after_day}",
        "notes": f"CL-Splats scene {scene.name}, day {before_day} -> day {after_day}" + ("" if masks_dir else " (no ground-truth masks)"),
        "source": str(scene.resolve()),
        "source_layout": "CL-Splats real scene (images/day_<N>_*, sparse/0: one COLMAP solve)",
        "timesteps": {"before": before_day, "after": after_day, "present": present},
    }
    if masks_dir is not None:
        info["change_classes"] = "binary: 1 marks changed pixels of any kind; score with binary metrics"
    return _write_pair(rec, groups, out, overwrite, info)
