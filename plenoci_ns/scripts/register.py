"""ns-plenoci-register: joint structure from motion over two raw captures, written as a scene pair."""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import tyro
from rich.console import Console
from tqdm import tqdm

from plenoci_ns.scripts._cli import run
from typing_extensions import Annotated

from plenoci_ns.data.register import RegisterOptions, RegistrationError, register_pair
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
    registration: Annotated[RegisterOptions, tyro.conf.OmitArgPrefixes] = field(default_factory=RegisterOptions)
    """How COLMAP registers the two captures (plenoci_ns.data.register.RegisterOptions)."""
    name: Optional[str] = None
    """Pair name for pair.json (default: the output folder's name)."""
    overwrite: bool = False
    """Replace an existing output folder."""


def main(cfg: RegisterConfig):
    con = Console(stderr=True)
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
        report = register_pair(cfg.before, cfg.after, cfg.output_dir, cfg.registration, overwrite=cfg.overwrite, name=cfg.name, stage=stage, image_progress=images)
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
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that a killed run removes its temporary folders
    run("ns-plenoci-register", main, tyro.cli(RegisterConfig))


if __name__ == "__main__":
    entrypoint()
