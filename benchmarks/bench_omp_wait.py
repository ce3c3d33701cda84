"""Train-step time of the compiled CPU backend under the OpenMP wait policy this process started with.

    OMP_NUM_THREADS=2 [OMP_WAIT_POLICY=PASSIVE] python benchmarks/bench_omp_wait.py [--reps 20] [--plenoci-first]

libgomp reads OMP_WAIT_POLICY once, when torch is imported, so the policy is chosen by the environment, or with
``--plenoci-first`` by importing plenoci_ns before torch (plenoci_ns/__init__.py sets PASSIVE unless the user chose
one). Scene: ``bench_render.py``'s random scene, 4,000 Gaussians, 128x96 (the suite's 128x96 model size); step:
``bench_cpu_backend.train_step``. Prints the median, min and max wall time of ``--reps`` steps after 3 warm-ups. Run
two at once to see a busy machine (BENCHMARKS.md, "OpenMP wait policy").
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
if "--plenoci-first" in sys.argv:
    import plenoci_ns  # noqa: F401  (before torch: sets OMP_WAIT_POLICY=PASSIVE)

import argparse  # noqa: E402
import os  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import torch  # noqa: E402

from bench_cpu_backend import _camera, _random_scene, train_step  # noqa: E402
from plenoci_ns.render import render  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--plenoci-first", action="store_true", help="import plenoci_ns before torch")
    args = ap.parse_args()
    g, cam = _random_scene(4000, seed=0, device="cpu"), _camera(device="cpu", width=128, height=96)
    with torch.no_grad():
        target = render(g, cam, backend="cpu")["rgb"].flip(1)
    for _ in range(3):
        train_step(g, cam, target, "cpu")
    ts = []
    for _ in range(args.reps):
        t = time.perf_counter()
        train_step(g, cam, target, "cpu")
        ts.append(time.perf_counter() - t)
    print(f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')} threads={torch.get_num_threads()} "
          f"train step median {statistics.median(ts) * 1e3:.1f} ms (min {min(ts) * 1e3:.1f}, max {max(ts) * 1e3:.1f})")


if __name__ == "__main__":
    main()
