"""ns-plenoci-register: joint structure from motion over two raw captures, written as a scene pair."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro

from plenoci_ns.data.scene_pair import ScenePairError


@dataclass
class RegisterConfig:
    """Register two folders of raw images (before, after) jointly with pycolmap and write a scene pair.

    Stages: SIFT feature extraction over both sets, matching, incremental mapping, then undistorted PNG images and
    two transforms.json in the model's one world frame; after/ holds out every 5th image (sorted by name, starting
    with the 5th) as test views. Images that failed to register are listed; no pair is written when fewer than
    --min-registered-fraction of either capture registered. The COLMAP model is kept in OUTPUT_DIR/colmap/sparse/0.
    """

    before: Path
    """Folder of the before capture's images (png/jpg/tif/bmp/webp)."""
    after: Path
    """Folder of the after capture's images."""
    output_dir: Path
    """Pair folder to write (before/, after/, pair.json, colmap/)."""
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
    name: Optional[str] = None
    """Pair name for pair.json (default: the output folder's name)."""
    verbose: bool = False
    """Show COLMAP's own log."""
    overwrite: bool = False
    """Replace an existing output folder."""


def main(cfg: RegisterConfig):
    from rich.console import Console
    from tqdm import tqdm

    from plenoci_ns.data.register import RegisterOptions, RegistrationError, register_pair

    con = Console(stderr=True)
    opts = RegisterOptions(
        camera_mode=cfg.camera_mode, camera_model=cfg.camera_model, matcher=cfg.matcher,
        min_registered_fraction=cfg.min_registered_fraction, max_image_size=cfg.max_image_size,
        max_num_features=cfg.max_num_features, num_threads=cfg.num_threads, seed=cfg.seed, verbose=cfg.verbose,
    )
    t0 = time.time()
    bar: list = [None]

    def stage(msg: str) -> None:
        if bar[0] is not None:
            bar[0].close()
            bar[0] = None
        con.print(f"[bold]\\[{time.time() - t0:7.1f} s][/bold] {msg}")

    def images(done: int, total: int) -> None:
        if bar[0] is None:
            bar[0] = tqdm(total=total, desc="registered images", unit="img", file=sys.stderr)
        bar[0].n = min(done, total)
        bar[0].refresh()

    try:
        report = register_pair(cfg.before, cfg.after, cfg.output_dir, opts, overwrite=cfg.overwrite, name=cfg.name, stage=stage, image_progress=images)
    except (RegistrationError, ScenePairError, FileExistsError, ValueError) as e:
        if bar[0] is not None:
            bar[0].close()
        con.print(f"[red]error:[/red] {e}")
        raise SystemExit(1) from e
    if bar[0] is not None:
        bar[0].close()
    for cap in ("before", "after"):
        n_ok, n_bad = len(report.registered[cap]), len(report.failed[cap])
        con.print(f"{cap}: {n_ok}/{n_ok + n_bad} registered" + (f"; failed: {', '.join(report.failed[cap])}" if n_bad else ""))
    con.print(f"{report.num_points} points, mean reprojection error {report.mean_reprojection_error_px:.3f} px, "
              f"{report.num_models} model(s); wrote {cfg.output_dir} in {time.time() - t0:.1f} s")
    return report


def entrypoint() -> None:
    import signal

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that a killed run removes its temporary folders
    main(tyro.cli(RegisterConfig))


if __name__ == "__main__":
    entrypoint()
