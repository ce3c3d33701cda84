"""The scene-pair layout (``../shared/spec/scene-pair-format.md``): reading, validating, splitting, writing.

A scene pair is two captures of one place, registered into one world frame::

    <pair>/
      before/transforms.json, before/images/<stem>.png
      after/transforms.json,  after/images/<stem>.png, after/change/<stem>.png (optional ground truth)
      pair.json (optional)

Everything here is small and dependency-light (numpy, OpenCV) so that training, diffing and evaluation code can
import it without pulling in the data tools' optional dependencies (Mitsuba, pycolmap).
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

#: Values allowed in a ground-truth change mask.
UNCHANGED, GEOMETRIC, APPEARANCE, IGNORE = 0, 1, 2, 255
CHANGE_VALUES = (UNCHANGED, GEOMETRIC, APPEARANCE, IGNORE)
#: Every ``HOLDOUT_EVERY``-th image (sorted by name, starting with the ``HOLDOUT_EVERY``-th) is held out.
HOLDOUT_EVERY = 5
_INTRINSICS = ("fl_x", "fl_y", "cx", "cy", "w", "h")


class ScenePairError(ValueError):
    """Bad scene-pair input. The message names the offending file and says how to fix it."""


# --------------------------------------------------------------------------------------------------------------
# Splits
# --------------------------------------------------------------------------------------------------------------


def _name_key(filename: str) -> tuple[str, str]:
    return (PurePosixPath(filename.replace("\\", "/")).name, filename)


def default_split(filenames: Sequence[str]) -> tuple[list[str], list[str]]:
    """The paper's split: sort by file name, hold out every 5th starting with the 5th (sorted index 4, 9, 14, ...).

    Returns ``(train, test)``, each sorted by file name. Duplicate names are an error.
    """
    names = sorted(filenames, key=_name_key)
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ScenePairError(f"default_split: duplicate file names {dup[:5]}")
    train = [n for i, n in enumerate(names) if i % HOLDOUT_EVERY != HOLDOUT_EVERY - 1]
    test = [n for i, n in enumerate(names) if i % HOLDOUT_EVERY == HOLDOUT_EVERY - 1]
    return train, test


def _norm_rel(p: str | os.PathLike, capture_dir: Path | None) -> str:
    """A frame path as a normalised POSIX path relative to the capture folder (absolute paths made relative)."""
    path = Path(p)
    if path.is_absolute() and capture_dir is not None:
        try:
            path = path.resolve().relative_to(Path(capture_dir).resolve())
        except ValueError:
            pass
    return PurePosixPath(os.path.normpath(str(path)).replace("\\", "/")).as_posix()


def split_of(transforms: Mapping[str, Any], capture_dir: str | os.PathLike | None = None) -> tuple[list[str], list[str]]:
    """(train, test) frame ``file_path`` values of one capture.

    Honours nerfstudio's ``train_filenames`` / ``test_filenames`` when present (one of them alone means "the rest"
    for the other); otherwise :func:`default_split`. Returned names are the frames' ``file_path`` strings,
    normalised (POSIX, relative to ``capture_dir``), sorted by file name.
    """
    cdir = Path(capture_dir) if capture_dir is not None else None
    where = transforms.get("_path", "transforms.json")
    frames = [_norm_rel(f["file_path"], cdir) for f in transforms["frames"]]
    has_train, has_test = "train_filenames" in transforms, "test_filenames" in transforms
    if not (has_train or has_test):
        return default_split(frames)
    known = set(frames)

    def listed(key: str) -> set[str]:
        vals = transforms[key]
        if not isinstance(vals, list):
            raise ScenePairError(f"{where}: '{key}' must be a list of frame file paths")
        out = {_norm_rel(v, cdir) for v in vals}
        unknown = sorted(out - known)
        if unknown:
            raise ScenePairError(
                f"{where}: '{key}' names {len(unknown)} file(s) that are no frame's file_path, e.g. {unknown[:3]}; "
                "list them exactly as in frames[].file_path (e.g. 'images/0004.png')"
            )
        return out

    train = listed("train_filenames") if has_train else None
    test = listed("test_filenames") if has_test else None
    if train is None:
        train = known - test  # type: ignore[operator]
    if test is None:
        test = known - train
    both = sorted(train & test)
    if both:
        raise ScenePairError(f"{where}: {len(both)} file(s) are in both train_filenames and test_filenames, e.g. {both[:3]}")
    return sorted(train, key=_name_key), sorted(test, key=_name_key)


# --------------------------------------------------------------------------------------------------------------
# transforms.json
# --------------------------------------------------------------------------------------------------------------


def load_transforms(path: str | os.PathLike) -> dict:
    """Read and validate a nerfstudio ``transforms.json``; errors name the file and the fix.

    Checks: valid JSON object; a non-empty ``frames`` list; each frame has ``file_path`` and a 4x4 finite
    ``transform_matrix`` (camera-to-world, OpenGL convention) with an orthonormal rotation; intrinsics
    ``fl_x, fl_y, cx, cy, w, h`` given at the top level or per frame; unique ``file_path`` values.
    The returned dict carries the source path under ``"_path"`` (not written back by :func:`write_transforms`).
    """
    path = Path(path)
    if path.is_dir():
        path = path / "transforms.json"
    if not path.is_file():
        raise ScenePairError(f"{path}: not found; a capture folder must contain transforms.json (nerfstudio format)")
    try:
        meta = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ScenePairError(f"{path}: not valid JSON ({e}); regenerate it or fix the syntax") from e
    if not isinstance(meta, dict):
        raise ScenePairError(f"{path}: top level must be a JSON object with a 'frames' list")
    frames = meta.get("frames")
    if not isinstance(frames, list) or not frames:
        raise ScenePairError(f"{path}: needs a non-empty 'frames' list")
    seen: set[str] = set()
    for i, fr in enumerate(frames):
        if not isinstance(fr, dict) or "file_path" not in fr:
            raise ScenePairError(f"{path}: frames[{i}] has no 'file_path'")
        if "transform_matrix" not in fr:
            raise ScenePairError(f"{path}: frames[{i}] ({fr['file_path']}) has no 'transform_matrix' (4x4 camera-to-world)")
        try:
            m = np.asarray(fr["transform_matrix"], dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise ScenePairError(f"{path}: frames[{i}] ({fr['file_path']}) transform_matrix is not numeric") from e
        if m.shape != (4, 4) or not np.all(np.isfinite(m)):
            raise ScenePairError(
                f"{path}: frames[{i}] ({fr['file_path']}) transform_matrix must be a finite 4x4 matrix, got shape {m.shape}"
            )
        r = m[:3, :3]
        if not np.allclose(r.T @ r, np.eye(3), atol=1e-3) or not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
            raise ScenePairError(
                f"{path}: frames[{i}] ({fr['file_path']}) transform_matrix is not a rigid camera-to-world transform "
                "(rotation not orthonormal or last row not [0,0,0,1]); scale belongs in the translation only"
            )
        for k in _INTRINSICS:
            if k not in meta and k not in fr:
                raise ScenePairError(f"{path}: intrinsic '{k}' missing (neither top level nor frames[{i}])")
        key = _norm_rel(fr["file_path"], path.parent)
        if key in seen:
            raise ScenePairError(f"{path}: file_path '{fr['file_path']}' appears twice")
        seen.add(key)
    meta["_path"] = str(path)
    split_of(meta, path.parent)  # validates train/test lists
    return meta


def write_transforms(path: str | os.PathLike, transforms: Mapping[str, Any]) -> None:
    """Write a transforms.json (indent 2; private keys starting with ``_`` dropped)."""
    data = {k: v for k, v in transforms.items() if not k.startswith("_")}
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def make_transforms(
    intrinsics: Mapping[str, Any],
    frames: Iterable[Mapping[str, Any]],
    train_filenames: Sequence[str] | None = None,
    test_filenames: Sequence[str] | None = None,
    **extra: Any,
) -> dict:
    """Assemble a transforms.json dict. ``intrinsics`` holds the shared fl_x, fl_y, cx, cy, w, h (+ camera_model,
    k1, ...); intrinsics that differ between frames go in the frames instead (nerfstudio ignores per-frame values of
    keys that are also given at the top level).

    Frame ``transform_matrix`` values may be numpy arrays; they are converted to nested lists.
    """
    frames = list(frames)
    missing = [k for k in _INTRINSICS if k not in intrinsics and not all(k in f for f in frames)]
    if missing:
        raise ValueError(f"make_transforms: intrinsics {missing} neither shared nor given in every frame")
    out: dict[str, Any] = {"camera_model": "OPENCV", **dict(intrinsics)}
    out.update(extra)
    fr_out = []
    for fr in frames:
        f = dict(fr)
        f["transform_matrix"] = np.asarray(f["transform_matrix"], dtype=np.float64).round(9).tolist()
        fr_out.append(f)
    out["frames"] = fr_out
    if train_filenames is not None:
        out["train_filenames"] = list(train_filenames)
    if test_filenames is not None:
        out["test_filenames"] = list(test_filenames)
    return out


# --------------------------------------------------------------------------------------------------------------
# Change masks
# --------------------------------------------------------------------------------------------------------------


def read_change_mask(path: str | os.PathLike) -> np.ndarray:
    """Read a ground-truth change mask: single-channel uint8 PNG with values in {0, 1, 2, 255}."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    path = Path(path)
    if not path.is_file():
        raise ScenePairError(f"{path}: change mask not found")
    m = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if m is None:
        raise ScenePairError(f"{path}: cannot be read as an image; change masks are single-channel uint8 PNGs")
    if m.ndim != 2 or m.dtype != np.uint8:
        raise ScenePairError(
            f"{path}: change mask must be single-channel uint8 (values 0/1/2/255), got shape {m.shape} dtype {m.dtype}"
        )
    bad = np.setdiff1d(np.unique(m), CHANGE_VALUES)
    if bad.size:
        raise ScenePairError(
            f"{path}: change mask has values {bad[:8].tolist()}; allowed are 0 unchanged, 1 geometric, "
            "2 appearance, 255 ignore (a binary 0/255 mask from elsewhere must be converted: 255 -> 1)"
        )
    return m


def write_change_mask(path: str | os.PathLike, mask: np.ndarray) -> None:
    """Write a change mask as a single-channel uint8 PNG (validates the values)."""
    import cv2  # deferred: cv2 is heavy; data.* imports only numpy (fast CLI --help)

    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"write_change_mask({path}): mask must be 2-D, got shape {mask.shape}")
    bad = np.setdiff1d(np.unique(mask), CHANGE_VALUES)
    if bad.size:
        raise ValueError(f"write_change_mask({path}): values {bad[:8].tolist()} not in {CHANGE_VALUES}")
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), mask.astype(np.uint8)):
        raise OSError(f"cannot write {path}")


# --------------------------------------------------------------------------------------------------------------
# A pair on disk
# --------------------------------------------------------------------------------------------------------------


def _stem(file_path: str) -> str:
    return PurePosixPath(file_path).stem


@dataclass(frozen=True)
class ScenePair:
    """A scene pair on disk. ``ScenePair(root)``; :meth:`validate` checks both captures."""

    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def before(self) -> Path:
        return self.root / "before"

    @property
    def after(self) -> Path:
        return self.root / "after"

    @property
    def pair_json(self) -> Path:
        return self.root / "pair.json"

    def transforms(self, which: str) -> dict:
        """Validated transforms of ``"before"`` or ``"after"``."""
        if which not in ("before", "after"):
            raise ValueError(f"which must be 'before' or 'after', got {which!r}")
        return load_transforms(self.root / which / "transforms.json")

    def info(self) -> dict:
        """Contents of pair.json ({} when absent)."""
        if not self.pair_json.is_file():
            return {}
        try:
            return json.loads(self.pair_json.read_text())
        except json.JSONDecodeError as e:
            raise ScenePairError(f"{self.pair_json}: not valid JSON ({e})") from e

    def eval_stems(self) -> list[str]:
        """Stems of after/'s test views: the evaluation views of the pair."""
        _, test = split_of(self.transforms("after"), self.after)
        return [_stem(t) for t in test]

    def change_mask_path(self, stem: str) -> Path:
        """Ground-truth mask path of an evaluation view: the frame's ``change_mask_path`` if set, else change/<stem>.png."""
        meta = self.transforms("after")
        for fr in meta["frames"]:
            if _stem(fr["file_path"]) == stem and "change_mask_path" in fr:
                return self.after / fr["change_mask_path"]
        return self.after / "change" / f"{stem}.png"

    def has_change_gt(self) -> bool:
        """Whether every evaluation view has a ground-truth mask file."""
        return all(self.change_mask_path(s).is_file() for s in self.eval_stems())

    def validate(self, check_images: bool = True) -> None:
        """Check both transforms.json files and (optionally) that every referenced image exists."""
        for which in ("before", "after"):
            cdir = self.root / which
            if not cdir.is_dir():
                raise ScenePairError(f"{cdir}: missing; a scene pair has before/ and after/ capture folders")
            meta = self.transforms(which)
            if check_images:
                for fr in meta["frames"]:
                    p = cdir / fr["file_path"]
                    if not p.is_file():
                        raise ScenePairError(f"{cdir / 'transforms.json'}: frame image {fr['file_path']} not found at {p}")


# --------------------------------------------------------------------------------------------------------------
# Writing outputs safely
# --------------------------------------------------------------------------------------------------------------


def check_output_dir(out: str | os.PathLike, overwrite: bool) -> Path:
    """Refuse an existing output unless ``overwrite``; call before long work. Returns the path."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} already exists; pass --overwrite to replace it, or choose another output folder")
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a folder; remove it or choose another output folder")
    return out


class AtomicOutputDir:
    """Write a folder atomically: work in a sibling temp folder, move it into place only when complete.

    ``with AtomicOutputDir(out, overwrite) as tmp: ...write into tmp...``. On an exception the temp folder is
    removed and ``out`` is left untouched. An existing ``out`` is only replaced when ``overwrite`` is true. The
    folder gets the permissions of one made with ``mkdir`` (umask), not mkdtemp's 0700.
    """

    def __init__(self, out: str | os.PathLike, overwrite: bool = False):
        self.out = check_output_dir(out, overwrite)
        self.overwrite = overwrite
        self.tmp: Path | None = None

    def __enter__(self) -> Path:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=self.out.parent))
        um = os.umask(0)
        os.umask(um)
        os.chmod(self.tmp, 0o777 & ~um)  # mkdtemp makes 0700; the output is an ordinary folder
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        assert self.tmp is not None
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return
        if self.out.exists():
            check_output_dir(self.out, self.overwrite)  # it may have appeared meanwhile
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.replace(self.out, old / "x")
            os.replace(self.tmp, self.out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(self.tmp, self.out)


def write_pair_json(root: str | os.PathLike, info: Mapping[str, Any]) -> None:
    """Write pair.json ({"name": ..., "notes": ..., plus tool-specific keys})."""
    if "name" not in info:
        raise ValueError("pair.json needs a 'name'")
    Path(root, "pair.json").write_text(json.dumps(dict(info), indent=2) + "\n")
