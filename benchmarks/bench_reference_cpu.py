"""CPU timing of the pure-PyTorch reference renderer (50k random Gaussians, 320x240), process time, median of 3.

    python benchmarks/bench_reference_cpu.py [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from scenes import orbit_camera, random_scene  # noqa: E402

from plenoci_ns.render.intersect import prepare_view, tile_lists  # noqa: E402
from plenoci_ns.render.reference import render_torch  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--n", type=int, default=50000)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    g = random_scene(args.n, sh_degree=3, seed=0, dtype=torch.float32, scale_range=(-4.5, -3.0))
    cam = orbit_camera(0.3, width=320, height_px=240, dtype=torch.float32)
    n_isect = tile_lists(prepare_view(g, cam), cam).flatten_ids.numel()
    print(f"{args.n} Gaussians, 320x240, {n_isect} tile intersections, {args.threads} thread(s)")
    for d in (False, True):
        ts = []
        for _ in range(3):
            c = time.process_time()
            render_torch(g, cam, derivatives=d)
            ts.append(time.process_time() - c)
        print(f"derivatives={d}: CPU time median {statistics.median(ts):.2f} s ({', '.join(f'{t:.2f}' for t in ts)})")


if __name__ == "__main__":
    main()
