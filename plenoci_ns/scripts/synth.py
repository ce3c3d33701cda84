"""ns-plenoci-synth: render the synthetic scene-change benchmark (Mitsuba 3, CPU) into the scene-pair layout."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import tyro

from plenoci_ns.scripts._cli import run

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data.scene_pair import AtomicOutputDir, check_output_dir


@dataclass
class SynthConfig:
    """Render procedural table-top scene pairs with ground truth (class masks, instance ids, depth).

    Each pair is written to OUTPUT_DIR/<pair>/ (before/, after/, pair.json, preview.png). Existing pair folders are
    never replaced unless --overwrite is given; each pair is written to a temporary folder and moved into place
    only when complete.
    """

    output_dir: Path = Path("data/synth")
    """Folder that receives one sub-folder per pair."""
    pairs: tuple[str, ...] = S.PAIR_NAMES
    """Pairs to render (any of: geometric_move, geometric_add_remove, appearance_recolor, mixed_move_recolor,
    lighting_relit, nochange)."""
    small: bool = False
    """Preset for CPU tests and CI: 96x72, 64 spp, path depth 6, 32 before and 30 after views. Explicit options
    below override it."""
    width: Optional[int] = None
    """Image width in pixels (default 256, small 96)."""
    height: Optional[int] = None
    """Image height in pixels (default 192, small 72)."""
    spp: Optional[int] = None
    """Samples per pixel of Mitsuba's path tracer, a square number (multi-jittered sampler; default 64, small 64)."""
    max_depth: Optional[int] = None
    """Maximum path depth (default 6, small 6)."""
    n_before: Optional[int] = None
    """Number of views of the before capture (default 40, small 32)."""
    n_after: Optional[int] = None
    """Number of views of the after capture; every 5th (sorted, starting with the 5th) is a held-out test view
    with ground truth (default 40, small 30)."""
    ignore_px: Optional[int] = None
    """Half-width in pixels of the ignore band (255) at change boundaries (default max(1, round(width/160)))."""
    ignore_threshold: float = 0.05
    """sRGB difference (0-1, 3x3 mean, max over channels) between the after render and the before scene rendered
    from the same view above which unchanged pixels are ignored (shadows and reflections of changed objects)."""
    points: int = 0
    """If > 0, write before/ and after/sparse_pc.ply (nerfstudio's ply_file_path) with this many coloured points
    back-projected from the depth of the train views: ground-truth geometry standing in for SfM points, e.g. to
    initialise Gaussians. Off by default (stock nerfstudio loads PLY files through Open3D, see docs/data.md)."""
    seed: int = 0
    """Seed of layouts, textures, trajectories and render noise (same seed, same output up to Mitsuba's ~1/255
    non-determinism)."""
    overwrite: bool = False
    """Replace existing pair folders."""

    def settings(self):
        from plenoci_ns.data.synth import RenderSettings

        st = RenderSettings.small() if self.small else RenderSettings()
        st.points = self.points
        for k in ("width", "height", "spp", "max_depth", "n_before", "n_after", "ignore_px"):
            v = getattr(self, k)
            if v is not None:
                setattr(st, k, v)
        st.ignore_threshold = self.ignore_threshold
        return st


def main(cfg: SynthConfig) -> list[Path]:
    from tqdm import tqdm

    from plenoci_ns.data.synth import count_renders, generate_pair, require_mitsuba

    # validate everything before rendering anything
    unknown = [p for p in cfg.pairs if p not in S.PAIR_NAMES]
    if unknown:
        raise SystemExit(f"unknown pair(s) {unknown}; choose from {', '.join(S.PAIR_NAMES)}")
    if len(set(cfg.pairs)) != len(cfg.pairs):
        raise SystemExit(f"--pairs lists a pair twice: {list(cfg.pairs)}")
    st = cfg.settings()
    try:
        st.validate()
    except ValueError as e:
        raise SystemExit(f"bad render settings: {e}") from e
    for p in cfg.pairs:
        try:
            check_output_dir(cfg.output_dir / p, cfg.overwrite)
        except FileExistsError as e:
            raise SystemExit(str(e)) from e
    require_mitsuba()
    specs = [S.make_pair(p, cfg.seed) for p in cfg.pairs]
    total = sum(count_renders(s, st) for s in specs)
    written = []
    print(f"Rendering {len(specs)} pair(s) at {st.width}x{st.height}, {st.spp} spp, {st.n_before}+{st.n_after} views -> {cfg.output_dir}")
    with tqdm(total=total, unit="render", desc="synth", file=sys.stderr) as bar:
        for spec in specs:
            bar.set_postfix_str(spec.name)
            t = time.time()
            with AtomicOutputDir(cfg.output_dir / spec.name, cfg.overwrite) as tmp:
                generate_pair(spec, st, tmp, progress=bar.update)
            written.append(cfg.output_dir / spec.name)
            tqdm.write(f"  {spec.name}: {time.time() - t:.1f} s -> {cfg.output_dir / spec.name}", file=sys.stderr)
    return written


def entrypoint() -> None:
    import signal

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that a killed run removes its temporary folder
    run("ns-plenoci-synth", main, tyro.cli(SynthConfig))


if __name__ == "__main__":
    entrypoint()
