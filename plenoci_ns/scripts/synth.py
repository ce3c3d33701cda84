"""ns-plenoci-synth: render the synthetic scene-change benchmark (Mitsuba 3, CPU) into the scene-pair layout."""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import tyro
from tqdm import tqdm

from plenoci_ns.scripts._cli import run

from plenoci_ns.data import synth_scenes as S
from plenoci_ns.data import synth_suite as U
from plenoci_ns.data.scene_pair import AtomicOutputDir, check_output_dir
from plenoci_ns.data.suite import SuiteError, validate_suite
from plenoci_ns.data.synth import RenderSettings, count_renders, generate_pair, require_mitsuba
from plenoci_ns.data.synth_suite import suite_settings


@dataclass
class SynthConfig:
    """Render procedural scene pairs with ground truth (class masks, instance ids, depth).

    Default: the six fixed table-top pairs, each written to OUTPUT_DIR/<pair>/ (before/, after/, pair.json,
    preview.png). With --suite: a randomized benchmark of room pairs from --seed in two fixed disjoint splits,
    OUTPUT_DIR/calib/<pair>/ and OUTPUT_DIR/test/<pair>/, plus OUTPUT_DIR/suite.json (the manifest: seed, splits,
    per pair its change types, nuisances and objects); default preset 96x72, 64 spp, 32 + 30 views, 12 + 12 pairs.
    Existing outputs are never replaced unless --overwrite is given; each pair is written to a temporary folder and
    moved into place only when complete.
    """

    output_dir: Optional[Path] = None
    """Folder that receives one sub-folder per pair (default data/synth; with --suite, data/suite)."""
    suite: bool = False
    """Render the randomized benchmark suite (see above) instead of the six fixed pairs. Pair i of a split draws
    from SeedSequence(entropy=seed, spawn_key=(split, i, attempt)): calib and test are disjoint by construction and
    fixed for a seed; the project's suite uses --seed 2026 (the default with --suite)."""
    n_calib: int = 12
    """--suite: number of pairs of the calib split (the only data thresholds may be fitted on)."""
    n_test: int = 12
    """--suite: number of pairs of the test split (reported, never tuned on)."""
    schedule: Literal["standard", "dense", "appearance"] = "standard"
    """--suite: which change types the pairs get. 'standard': the project's suite (move, add, remove, repaint,
    retexture, multi, none, relit, with nuisances). 'dense': every pair changes at least 60 % of its room's objects
    (moves, adds, removes, repaints, retextures mixed), a scene where the changes dominate. 'appearance': repaints
    and retextures of one object, alone and under relighting, exposure and another trajectory, beside relit and
    exposure-changed pairs without change. Render 'dense' or 'appearance' as an extra set with its own --seed and
    output folder."""
    resume: bool = False
    """--suite: finish an interrupted suite in OUTPUT_DIR (keeps its finished pairs, renders the rest)."""
    add_points: int = 0
    """--suite: do not render; give every pair of the finished suite in OUTPUT_DIR sparse_pc.ply point clouds of
    this many points per capture, back-projected from the depth PNGs of the train views (what --points does at render
    time; with --overwrite existing clouds are replaced)."""
    pairs: tuple[str, ...] = S.PAIR_NAMES
    """Pairs to render (any of: geometric_move, geometric_add_remove, appearance_recolor, mixed_move_recolor,
    lighting_relit, nochange)."""
    small: bool = False
    """Preset for CPU tests and CI: 96x72, 64 spp, path depth 6, 32 before and 30 after views. Explicit options
    below override it."""
    width: Optional[int] = None
    """Image width in pixels (default 256, small 96, suite 96)."""
    height: Optional[int] = None
    """Image height in pixels (default 192, small 72, suite 72)."""
    spp: Optional[int] = None
    """Samples per pixel of Mitsuba's path tracer, a square number (multi-jittered sampler; default 64, small 64, suite 64)."""
    max_depth: Optional[int] = None
    """Maximum path depth (default 6, small 6)."""
    n_before: Optional[int] = None
    """Number of views of the before capture (default 40, small 32, suite 32)."""
    n_after: Optional[int] = None
    """Number of views of the after capture; every 5th (sorted, starting with the 5th) is a held-out test view
    with ground truth (default 40, small 30, suite 30)."""
    ignore_px: Optional[int] = None
    """Half-width in pixels of the ignore band (255) at change boundaries (default max(1, round(width/160)))."""
    ignore_threshold: float = 0.05
    """sRGB difference (0-1, 3x3 mean, max over channels) between the after render and the before scene rendered
    from the same view above which unchanged pixels are ignored (shadows and reflections of changed objects)."""
    points: int = 0
    """If > 0, write before/ and after/sparse_pc.ply (nerfstudio's ply_file_path) with this many coloured points
    back-projected from the depth of the train views: ground-truth geometry standing in for SfM points, e.g. to
    initialise Gaussians. Off by default (stock nerfstudio loads PLY files through Open3D, see docs/data.md)."""
    seed: Optional[int] = None
    """Seed of layouts, textures, trajectories and render noise (same seed, same output up to Mitsuba's ~1/255
    non-determinism). Default 0; with --suite 2026."""
    overwrite: bool = False
    """Replace existing pair folders."""

    def settings(self):
        st = suite_settings() if self.suite else RenderSettings.small() if self.small else RenderSettings()
        st.points = self.points
        for k in ("width", "height", "spp", "max_depth", "n_before", "n_after", "ignore_px"):
            v = getattr(self, k)
            if v is not None:
                setattr(st, k, v)
        st.ignore_threshold = self.ignore_threshold
        return st


def main_suite(cfg: SynthConfig) -> Path:
    if cfg.pairs != S.PAIR_NAMES:
        raise SystemExit("--pairs names the six fixed pairs and does not apply with --suite")
    if cfg.small:
        raise SystemExit("--small is the fixed pairs' preset; --suite has its own (96x72); set --width/--height etc. instead")
    if cfg.n_calib < 0 or cfg.n_test < 0 or cfg.n_calib + cfg.n_test == 0:
        raise SystemExit("--n-calib and --n-test must be >= 0 and not both 0")
    if cfg.overwrite and cfg.resume:
        raise SystemExit("--overwrite and --resume exclude each other")
    out = cfg.output_dir or Path("data/suite")
    if cfg.add_points:
        if cfg.add_points < 0:
            raise SystemExit("--add-points must be > 0")
        try:
            U.add_suite_points(out, cfg.add_points, overwrite=cfg.overwrite)
        except (SuiteError, FileExistsError) as e:
            raise SystemExit(str(e)) from e
        print(f"Added {cfg.add_points} points per capture to every pair of {out}")
        return out
    seed = U.DEFAULT_SUITE_SEED if cfg.seed is None else cfg.seed
    st = cfg.settings()
    try:
        st.validate()
    except ValueError as e:
        raise SystemExit(f"bad render settings: {e}") from e
    counts = {"calib": cfg.n_calib, "test": cfg.n_test}
    total = sum(count_renders(U.first_pair(seed, sp, i, cfg.schedule)[1], st) for sp, n in counts.items()
                for i in range(n))
    print(f"Rendering suite seed {seed} ({cfg.schedule} schedule): {cfg.n_calib} calib + {cfg.n_test} test pairs at "
          f"{st.width}x{st.height}, {st.spp} spp, "
          f"{st.n_before}+{st.n_after} views -> {out}")
    t = time.time()
    with tqdm(total=total, unit="render", desc="suite", file=sys.stderr) as bar:
        try:
            U.generate_suite(out, seed, counts, st, overwrite=cfg.overwrite, resume=cfg.resume, progress=bar.update,
                             log=lambda m: tqdm.write(m, file=sys.stderr), schedule=cfg.schedule)
        except FileExistsError as e:
            raise SystemExit(str(e)) from e
    validate_suite(out)
    print(f"Suite written to {out} ({time.time() - t:.0f} s); manifest {out / U.MANIFEST}")
    return out


def main(cfg: SynthConfig) -> list[Path]:
    if cfg.suite:
        return [main_suite(cfg)]
    if cfg.resume or cfg.add_points or cfg.schedule != "standard":
        raise SystemExit("--resume, --add-points and --schedule apply to --suite only")
    cfg.output_dir = cfg.output_dir or Path("data/synth")
    cfg.seed = 0 if cfg.seed is None else cfg.seed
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
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that a killed run removes its temporary folder
    run("ns-plenoci-synth", main, tyro.cli(SynthConfig))


if __name__ == "__main__":
    entrypoint()
