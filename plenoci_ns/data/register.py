"""Joint registration of two raw captures (before, after) with pycolmap, written as a scene pair.

Stages: validate inputs -> SIFT feature extraction over both sets -> matching (exhaustive or sequential) ->
incremental mapping -> pick the largest model -> check the registered fraction of each capture -> undistort to
pinhole and write both captures in the model's one world frame (``../shared/spec/scene-pair-format.md``).

World frame: the COLMAP model's (arbitrary similarity); transform matrices are camera-to-world, OpenGL axes.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal

from PIL import Image

from plenoci_ns.data.colmap_utils import CaptureView, write_colmap_capture
from plenoci_ns.data.scene_pair import AtomicOutputDir, ScenePairError, check_output_dir, write_pair_json

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")
CAPTURES = ("before", "after")


class RegistrationError(RuntimeError):
    """Registration could not produce a pair (too few images registered, no model, ...)."""


@dataclass
class RegisterOptions:
    """How the two captures are registered (also the options of ``ns-plenoci-register``)."""

    camera_mode: Literal["auto", "single", "per-capture", "per-image"] = "auto"
    """Intrinsics sharing. auto: one camera when all images have one size and EXIF camera, one per capture when each
    capture has, else one per image."""
    camera_model: str = "SIMPLE_RADIAL"
    """COLMAP camera model to estimate (e.g. SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, OPENCV)."""
    matcher: Literal["exhaustive", "sequential"] = "exhaustive"
    """exhaustive: all image pairs (best for a few hundred images); sequential: neighbours by file name (videos)."""
    min_registered_fraction: float = 0.9
    """Refuse to write the pair when either capture registers less than this fraction of its images."""
    max_image_size: int = 3200
    """Images are downscaled to this longer side for feature extraction."""
    max_num_features: int = 8192
    """SIFT features per image."""
    num_threads: int = -1
    """Threads for COLMAP (-1: all cores)."""
    seed: int = 0
    """Random seed of the mapper."""
    verbose: bool = False
    """Show COLMAP's own log."""


@dataclass
class RegistrationReport:
    registered: dict[str, list[str]] = field(default_factory=dict)
    failed: dict[str, list[str]] = field(default_factory=dict)
    camera_mode: str = ""
    num_models: int = 0
    num_points: int = 0
    mean_reprojection_error_px: float = float("nan")
    seconds: dict[str, float] = field(default_factory=dict)

    def fraction(self, cap: str) -> float:
        n = len(self.registered.get(cap, [])) + len(self.failed.get(cap, []))
        return len(self.registered.get(cap, [])) / n if n else 0.0

    def to_json(self) -> dict:
        return {
            "registered": {k: len(v) for k, v in self.registered.items()},
            "failed": self.failed,
            "registered_fraction": {k: round(self.fraction(k), 4) for k in CAPTURES},
            "camera_mode": self.camera_mode,
            "num_models": self.num_models,
            "num_points3D": self.num_points,
            "mean_reprojection_error_px": round(self.mean_reprojection_error_px, 4),
            "seconds": {k: round(v, 2) for k, v in self.seconds.items()},
        }


def list_images(folder: Path, what: str) -> list[Path]:
    """Sorted image files of a capture folder; errors name the folder and the fix."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ScenePairError(f"{folder}: {what} image folder not found")
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if len(files) < 2:
        raise ScenePairError(f"{folder}: {what} folder has {len(files)} image(s) ({', '.join(IMAGE_SUFFIXES)}); need at least 2")
    stems = [p.stem for p in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise ScenePairError(f"{folder}: several images share the stem(s) {dup[:5]} (e.g. a.jpg and a.png); rename them")
    return files


def _image_info(path: Path) -> tuple[int, int, tuple]:
    """(width, height, EXIF camera key) without decoding the whole image where possible."""
    try:
        with Image.open(path) as im:
            im.verify()
        with Image.open(path) as im:
            w, h = im.size
            exif = im.getexif() if hasattr(im, "getexif") else {}
            key = tuple(str(exif.get(t, "")) for t in (271, 272))  # Make, Model
            try:
                sub = exif.get_ifd(0x8769) if hasattr(exif, "get_ifd") else {}
                key += (str(sub.get(37386, "")),)  # FocalLength
            except Exception:  # noqa: BLE001 - EXIF is optional
                pass
    except Exception as e:  # noqa: BLE001
        raise ScenePairError(f"{path}: cannot be read as an image ({e}); remove or re-export it") from e
    return w, h, key


def decide_camera_mode(infos: dict[str, list[tuple[int, int, tuple]]], requested: str) -> str:
    """'single' when every image has one size and EXIF camera, 'per-capture' when each capture has, else 'per-image'
    (for ``auto``); a requested mode is returned unchanged."""
    if requested != "auto":
        return requested
    everything = {i for v in infos.values() for i in v}
    if len(everything) == 1:
        return "single"
    if all(len(set(v)) == 1 for v in infos.values()):
        return "per-capture"
    return "per-image"


def _pycolmap_mode(mode: str):
    import pycolmap  # deferred: pycolmap is heavy (keeps ns-plenoci-register --help fast)

    return {"single": pycolmap.CameraMode.SINGLE, "per-capture": pycolmap.CameraMode.PER_FOLDER, "per-image": pycolmap.CameraMode.PER_IMAGE}[mode]


Stage = Callable[[str], None]


def register_pair(
    before: Path,
    after: Path,
    output_dir: Path,
    opts: RegisterOptions = RegisterOptions(),
    overwrite: bool = False,
    name: str | None = None,
    stage: Stage | None = None,
    image_progress: Callable[[int, int], None] | None = None,
) -> RegistrationReport:
    """Register ``before`` and ``after`` image folders jointly and write the scene pair to ``output_dir``.

    Raises :class:`RegistrationError` (and writes nothing) when either capture registers less than
    ``opts.min_registered_fraction`` of its images. ``stage(msg)`` is told each stage as it starts;
    ``image_progress(done, total)`` after each registered image during mapping.
    """
    import pycolmap  # deferred: as above

    say = stage or (lambda m: None)
    if not 0.0 < opts.min_registered_fraction <= 1.0:
        raise ValueError("min_registered_fraction must be in (0, 1]")
    check_output_dir(output_dir, overwrite)
    files = {"before": list_images(before, "before"), "after": list_images(after, "after")}
    say(f"checking {len(files['before'])} + {len(files['after'])} images")
    infos = {cap: [_image_info(p) for p in fs] for cap, fs in files.items()}
    mode = decide_camera_mode(infos, opts.camera_mode)
    report = RegistrationReport(camera_mode=mode)
    if not opts.verbose:
        pycolmap.logging.minloglevel = 2  # errors only
    t_all = time.time()
    with tempfile.TemporaryDirectory(prefix="plenoci-register-") as tmp:
        ws = Path(tmp)
        img_root = ws / "images"
        names: list[str] = []
        for cap, fs in files.items():
            (img_root / cap).mkdir(parents=True)
            for p in fs:
                os.symlink(p.resolve(), img_root / cap / p.name)
                names.append(f"{cap}/{p.name}")
        db = ws / "database.db"

        t = time.time()
        say(f"feature extraction (SIFT, camera mode {mode}, model {opts.camera_model})")
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = opts.camera_model
        ext = pycolmap.FeatureExtractionOptions()
        ext.max_image_size = opts.max_image_size
        ext.num_threads = opts.num_threads
        ext.sift.max_num_features = opts.max_num_features
        pycolmap.extract_features(db, img_root, image_names=names, camera_mode=_pycolmap_mode(mode), reader_options=reader,
                                  extraction_options=ext, device=pycolmap.Device.cpu)
        report.seconds["features"] = time.time() - t

        t = time.time()
        say(f"feature matching ({opts.matcher})")
        mopt = pycolmap.FeatureMatchingOptions()
        mopt.num_threads = opts.num_threads
        if opts.matcher == "exhaustive":
            pycolmap.match_exhaustive(db, matching_options=mopt, device=pycolmap.Device.cpu)
        else:
            pycolmap.match_sequential(db, matching_options=mopt, device=pycolmap.Device.cpu)
        report.seconds["matching"] = time.time() - t

        t = time.time()
        say("incremental mapping")
        mapper = pycolmap.IncrementalPipelineOptions()
        mapper.random_seed = opts.seed
        mapper.num_threads = opts.num_threads
        mapper.multiple_models = True
        sparse = ws / "sparse"
        sparse.mkdir()
        count = [0]

        def _next() -> None:
            count[0] += 1
            if image_progress:
                image_progress(count[0], len(names))

        def _initial() -> None:  # the initial pair registers two images
            count[0] += 1
            _next()

        recs = pycolmap.incremental_mapping(db, img_root, sparse, options=mapper, initial_image_pair_callback=_initial, next_image_callback=_next)
        report.seconds["mapping"] = time.time() - t
        report.num_models = len(recs)
        if not recs:
            raise RegistrationError(
                f"no model could be built from {before} and {after}: too few feature matches. Check that the captures "
                "overlap and are textured; try --matcher exhaustive, larger --max-image-size or more images"
            )
        rec = max(recs.values(), key=lambda r: r.num_reg_images())
        reg_names = {rec.images[i].name for i in rec.reg_image_ids()}
        for cap, fs in files.items():
            report.registered[cap] = [p.name for p in fs if f"{cap}/{p.name}" in reg_names]
            report.failed[cap] = [p.name for p in fs if f"{cap}/{p.name}" not in reg_names]
        report.num_points = rec.num_points3D()
        report.mean_reprojection_error_px = float(rec.compute_mean_reprojection_error())
        low = [c for c in CAPTURES if report.fraction(c) < opts.min_registered_fraction]
        if low:
            detail = "; ".join(
                f"{c}: {len(report.registered[c])}/{len(files[c])} registered, failed: {', '.join(report.failed[c][:20])}"
                + (" ..." if len(report.failed[c]) > 20 else "")
                for c in low
            )
            raise RegistrationError(
                f"too few images registered (minimum fraction {opts.min_registered_fraction:.2f}) in {len(recs)} model(s): "
                f"{detail}. No pair was written. Add overlapping views, or lower --min-registered-fraction"
            )

        t = time.time()
        say("undistorting and writing the pair")
        by_name = {rec.images[i].name: rec.images[i] for i in rec.reg_image_ids()}
        with AtomicOutputDir(output_dir, overwrite) as out:
            for cap, fs in files.items():
                src = {p.name: p for p in fs}
                views = [CaptureView(by_name[f"{cap}/{n}"], src[n], Path(n).stem) for n in report.registered[cap]]
                write_colmap_capture(rec, views, out / cap, split=(cap == "after"))
            rec.write(_mkdir(out / "colmap" / "sparse" / "0"))
            report.seconds["write"] = time.time() - t
            report.seconds["total"] = time.time() - t_all
            write_pair_json(out, {
                "name": name or Path(output_dir).name,
                "notes": f"registered jointly with pycolmap {pycolmap.__version__} from {Path(before).resolve()} and {Path(after).resolve()}",
                "world": "COLMAP model frame (arbitrary similarity); transform_matrix is camera-to-world, OpenGL axes",
                "registration": report.to_json(),
                "options": {k: getattr(opts, k) for k in opts.__dataclass_fields__},
                "colmap_model": "colmap/sparse/0 (original, distorted camera models; image names are <capture>/<file>)",
            })
    return report


def _mkdir(p: Path) -> Path:
    p.mkdir(parents=True, exist_ok=True)
    return p
