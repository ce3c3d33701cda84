"""CPU benchmark: the compiled CPU backend (``backend="cpu"``) against the PyTorch reference (``backend="torch"``).

    OMP_NUM_THREADS=2 python benchmarks/bench_cpu_backend.py --out results.json

Random scenes as ``bench_render.py`` builds them (a 4 m box in front of the camera, scales chosen for the count),
float32, SH degree 3, at 160x120 with 20k Gaussians and 320x240 with 50k. Two timings per backend, both in this
process, medians (wall and process CPU time) of ``--reps`` runs after one warm-up:

- ``forward+derivatives``: ``render(..., derivatives=True)`` under ``torch.no_grad()`` (what PlenoCI does);
- ``train step``: forward of rgb/alpha/depth_z with autograd on every Gaussian parameter, then ``backward()`` of a
  photometric loss (what a plenoci-splat training step renders).

Before timing, the outputs and gradients of both backends are compared (max abs / relative), so a fast wrong
result cannot pass unnoticed. Threads: ``torch.get_num_threads()`` (set OMP_NUM_THREADS).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_render import camera as _camera, random_scene as _random_scene  # noqa: E402  (one scene, one camera)
from plenoci_ns.render import Camera, Gaussians, render  # noqa: E402

from _bench_scene import PARAMS, step_loss  # noqa: E402  (the training step's loss of every renderer benchmark)


def time_fn(fn, reps: int, warmup: int = 1):
    """Median wall and CPU (process: all threads) seconds of ``reps`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    ts, cs = [], []
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        fn()
        ts.append(time.perf_counter() - t)
        cs.append(time.process_time() - c)
    return statistics.median(ts), statistics.median(cs)


def train_step(g0: Gaussians, cam: Camera, target: torch.Tensor, backend: str):
    ps = {k: getattr(g0, k).detach().clone().requires_grad_(True) for k in PARAMS}
    out = render(Gaussians(**ps), cam, backend=backend, scale_eps=1e-3)
    step_loss(out, target).backward()
    return {k: v.grad for k, v in ps.items()}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", nargs="+", default=["160x120:20000", "320x240:50000"],
                    help="WxH:N cases (default: the issue's two)")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--reps-torch", type=int, default=3, help="repeats for the (slow) reference")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: as set)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    from plenoci_ns.render import cpu

    t = time.perf_counter()
    err = cpu.build_error()
    if err is not None:
        raise SystemExit(f"the CPU backend does not build here: {err}")
    print(f"extension ready in {time.perf_counter() - t:.1f} s; threads {torch.get_num_threads()}")
    rows = []
    for case in args.cases:
        size, n = case.split(":")
        W, H = (int(v) for v in size.split("x"))
        n = int(n)
        g, cam = _random_scene(n, device="cpu"), _camera("cpu", W, H)
        with torch.no_grad():
            a = render(g, cam, derivatives=True, backend="cpu")
            b = render(g, cam, derivatives=True, backend="torch")
        errs = {k: float((a[k].double() - b[k].double()).abs().max()) for k in ("rgb", "alpha", "depth", "dL")}
        errs["dL_rel"] = errs["dL"] / float(b["dL"].abs().max())
        errs["dominant_id_equal"] = float((a["dominant_id"] == b["dominant_id"]).double().mean())
        target = b["rgb"].detach().flip(1)
        ga, gb = train_step(g, cam, target, "cpu"), train_step(g, cam, target, "torch")
        errs.update({f"grad_{k}_rel": float((ga[k] - gb[k]).norm() / gb[k].norm().clamp_min(1e-30)) for k in PARAMS})

        def fwd(be):
            with torch.no_grad():
                render(g, cam, derivatives=True, backend=be)

        f_cpu, fc_cpu = time_fn(lambda: fwd("cpu"), args.reps)
        f_ref, fc_ref = time_fn(lambda: fwd("torch"), args.reps_torch, warmup=0)  # nothing to warm up (no JIT)
        s_cpu, sc_cpu = time_fn(lambda: train_step(g, cam, target, "cpu"), args.reps)
        s_ref, sc_ref = time_fn(lambda: train_step(g, cam, target, "torch"), args.reps_torch, warmup=0)
        row = dict(case=case, width=W, height=H, n=n, mean_contributors=float(b["n_contrib"].float().mean()),
                   fwd_deriv={"wall_s": {"cpu": f_cpu, "torch": f_ref, "ratio": f_ref / f_cpu},
                              "cpu_s": {"cpu": fc_cpu, "torch": fc_ref, "ratio": fc_ref / fc_cpu}},
                   train_step={"wall_s": {"cpu": s_cpu, "torch": s_ref, "ratio": s_ref / s_cpu},
                               "cpu_s": {"cpu": sc_cpu, "torch": sc_ref, "ratio": sc_ref / sc_cpu}},
                   agreement=errs)
        rows.append(row)
        print(f"{case}: {row['mean_contributors']:.1f} contributors/pixel\n"
              f"   forward+derivatives: wall cpu {f_cpu * 1e3:.0f} ms, torch {f_ref * 1e3:.0f} ms, x{f_ref / f_cpu:.1f}; "
              f"CPU time cpu {fc_cpu * 1e3:.0f} ms, torch {fc_ref * 1e3:.0f} ms, x{fc_ref / fc_cpu:.1f}\n"
              f"   train step (fwd+bwd): wall cpu {s_cpu * 1e3:.0f} ms, torch {s_ref * 1e3:.0f} ms, x{s_ref / s_cpu:.1f}; "
              f"CPU time cpu {sc_cpu * 1e3:.0f} ms, torch {sc_ref * 1e3:.0f} ms, x{sc_ref / sc_cpu:.1f}")
        print("   agreement: " + ", ".join(f"{k} {v:.1e}" for k, v in errs.items()))
    res = dict(rows=rows, threads=torch.get_num_threads(), host=platform.node(), cpu=platform.processor(),
               torch=torch.__version__, date=time.strftime("%Y-%m-%d %H:%M:%S"), reps=args.reps,
               reps_torch=args.reps_torch)
    if args.out:
        args.out.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
