"""ns-plenoci-import: convert public scene-change datasets (PASLCD, CL-Splats) into the scene-pair layout."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Optional, Union

import tyro

from plenoci_ns.scripts._cli import run

from plenoci_ns.data.importers import import_clsplats, import_paslcd
from plenoci_ns.data.scene_pair import ScenePairError


@dataclass
class PASLCD:
    """Import one PASLCD scene instance: pre-change images -> before/, post-change ('test' in the name) -> after/,
    gt_mask/ -> after/change/ (binary: 1 = changed). Images are undistorted to pinhole and written as PNG."""

    scene: Path
    """PASLCD scene instance folder (…/PASLCD/<Scene>/Instance_<k>, holding images/, sparse/0, gt_mask/), or the
    scene folder together with --instance."""
    output_dir: Path
    """Pair folder to write."""
    instance: Optional[int] = None
    """Pre-change instance when SCENE is the scene folder: 1 (same lighting as after) or 2 (different lighting)."""
    name: Optional[str] = None
    """Pair name for pair.json (default <Scene>_Instance_<k>)."""
    overwrite: bool = False
    """Replace an existing output folder."""

    def run(self) -> Path:
        return import_paslcd(self.scene, self.output_dir, self.instance, self.overwrite, self.name, log=_log)


@dataclass
class CLSplats:
    """Import a CL-Splats real scene (images/day_<N>_*, sparse/0 over all timesteps) as a before/after pair."""

    scene: Path
    """CL-Splats scene folder holding images/ and sparse/0."""
    output_dir: Path
    """Pair folder to write."""
    before_day: int = 0
    """Timestep of the before capture (the N of day_N_)."""
    after_day: Optional[int] = None
    """Timestep of the after capture (default: the first one after --before-day)."""
    masks_dir: Optional[Path] = None
    """Optional folder of binary change masks named by after-image stem (CL-Splats ships none)."""
    name: Optional[str] = None
    """Pair name for pair.json (default <scene>_day<B>_day<A>)."""
    overwrite: bool = False
    """Replace an existing output folder."""

    def run(self) -> Path:
        return import_clsplats(self.scene, self.output_dir, self.before_day, self.after_day, self.masks_dir, self.overwrite, self.name, log=_log)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)


Command = Union[
    Annotated[PASLCD, tyro.conf.subcommand("paslcd")],
    Annotated[CLSplats, tyro.conf.subcommand("clsplats")],
]


def main(cmd: Union[PASLCD, CLSplats]) -> Path:
    try:
        out = cmd.run()
    except (ScenePairError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(1) from e
    print(f"wrote {out}", file=sys.stderr)
    return out


def entrypoint() -> None:
    run("ns-plenoci-import", main, tyro.cli(Command))  # type: ignore[arg-type]


if __name__ == "__main__":
    entrypoint()
