"""Render benchmark (GPU): gsplat 3DGUT RGB vs our one-pass render with plenoptic derivatives, and PlenoCI.

    python benchmarks/bench_render.py --out results.json

At 1280x720 with 200k and 1M random Gaussians, one camera: medians over repeated runs (CUDA events), both
measured in the same process on the same GPU. Ours includes everything a call to ``render(..., derivatives=True,
backend="cuda", culling="gsplat")`` does (gsplat's UT projection and tile lists, our SH colours and their origin
derivative, the kernel); ``stages_ms`` splits it into the pre-pass (``cuda.prepare_views``) and the kernel launch on
a prepared pre-pass. PlenoCI is one view as the diff computes it (``plenoci(...)`` with the preset: the centre
render, the other 8 cameras of the 3x3 array in one batched pre-pass + launch, smoothing, structure tensors, 5x5
Jacobi eigenvalues, Canny), and its ratio is against one gsplat render.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from plenoci_ns.compat import require_gsplat  # noqa: E402
from plenoci_ns.plenoptic import default_config, plenoci  # noqa: E402
from plenoci_ns.render import Camera, Gaussians, render  # noqa: E402

from _bench_scene import CAMERA, scene_tensors  # noqa: E402  (the scene and camera of every renderer benchmark)


def random_scene(n: int, seed: int = 0, device="cuda") -> Gaussians:
    """n Gaussians in a 4 m box in front of the camera (``_bench_scene.scene_tensors``)."""
    return Gaussians(**scene_tensors(n, seed)).to(device)


def camera(device="cuda", width: int = 1280, height: int = 720) -> Camera:
    """The benchmark camera looking at :func:`random_scene` (``_bench_scene.CAMERA``; bench_cpu_backend.py's too)."""
    c = CAMERA
    return Camera.look_at(c["eye"], c["target"], c["up"], width=width, height=height, fov_deg=c["fov_deg"],
                          device=device)


def time_fn(fn, reps: int, warmup: int = 3):
    for _ in range(warmup):
        fn()
    torch.cuda.synchronize()
    times = []
    for _ in range(reps):
        a, b = torch.cuda.Event(enable_timing=True), torch.cuda.Event(enable_timing=True)
        a.record()
        fn()
        b.record()
        torch.cuda.synchronize()
        times.append(a.elapsed_time(b))
    return statistics.median(times), times


def peak_mem(fn) -> float:
    torch.cuda.synchronize()
    torch.cuda.reset_peak_memory_stats()
    base = torch.cuda.memory_allocated()
    fn()
    torch.cuda.synchronize()
    return (torch.cuda.max_memory_allocated() - base) / 2**20


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[200_000, 1_000_000])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    gsplat = require_gsplat()
    cam = camera()
    rows = []
    for n in args.sizes:
        g = random_scene(n)
        q = g.quats / g.quats.norm(dim=-1, keepdim=True)
        s, o, shs = torch.exp(g.scales), torch.sigmoid(g.opacities.reshape(-1)), g.shs()
        vm, K = cam.viewmat()[None], cam.K()[None]

        def gs():
            return gsplat.rasterization(g.means, q, s, o, shs, vm, K, cam.width, cam.height, sh_degree=3,
                                        packed=False, with_ut=True, with_eval3d=True)

        def ours():
            return render(g, cam, derivatives=True, backend="cuda", culling="gsplat")

        def ours_rgb():
            return render(g, cam, derivatives=False, backend="cuda", culling="gsplat")

        cfg = dataclasses.replace(default_config(), backend="cuda")

        def pl():
            return plenoci(g, cam, cfg)

        from plenoci_ns.render.cuda import prepare_views, render_cuda_batch

        def stage_prep():
            return prepare_views(g, [cam], derivatives=True, culling="gsplat")

        pv = stage_prep()

        def stage_kernel():
            return render_cuda_batch(g, [cam], derivatives=True, views=pv)

        t_prep, _ = time_fn(stage_prep, args.reps)
        t_kernel, _ = time_fn(stage_kernel, args.reps)
        n_isects = int(pv.flatten_ids.numel())
        t_gs, _ = time_fn(gs, args.reps)
        t_ours, _ = time_fn(ours, args.reps)
        t_rgb, _ = time_fn(ours_rgb, args.reps)
        t_pl, _ = time_fn(pl, max(3, args.reps // 4), warmup=1)
        m_gs, m_ours, m_pl = peak_mem(gs), peak_mem(ours), peak_mem(pl)
        cov = float((ours_rgb()["alpha"] > 0.5).float().mean())
        row = dict(n=n, gsplat_3dgut_rgb_ms=t_gs, ours_rgb_ms=t_rgb, ours_derivatives_ms=t_ours,
                   ratio_derivatives_vs_gsplat=t_ours / t_gs, ratio_rgb_vs_gsplat=t_rgb / t_gs, plenoci_view_ms=t_pl,
                   ratio_plenoci_vs_gsplat=t_pl / t_gs,
                   stages_ms=dict(prepass=t_prep, kernel_derivatives=t_kernel), n_isects=n_isects,
                   gsplat_n_isects=int(gs()[2]["flatten_ids"].numel()),
                   peak_mem_mib=dict(gsplat=m_gs, ours_derivatives=m_ours, plenoci=m_pl), coverage_alpha_gt_half=cov)
        rows.append(row)
        print(json.dumps(row), flush=True)
        g = None  # free the scene before the next size
        torch.cuda.empty_cache()
    info = dict(gpu=torch.cuda.get_device_name(), torch=torch.__version__, gsplat=gsplat.__version__,
                date=time.strftime("%Y-%m-%d"), resolution="1280x720", reps=args.reps, rows=rows)
    print("\n| Gaussians | gsplat 3DGUT RGB (ms) | ours RGB (ms) | ours RGB+dL (ms) | RGB+dL / gsplat | RGB / gsplat |"
          " pre-pass / kernel (ms) | PlenoCI view (ms) | PlenoCI / gsplat | peak MiB gsplat / ours RGB+dL / PlenoCI |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        m, st = r["peak_mem_mib"], r["stages_ms"]
        print(f"| {r['n']:,} | {r['gsplat_3dgut_rgb_ms']:.2f} | {r['ours_rgb_ms']:.2f} | {r['ours_derivatives_ms']:.2f} | "
              f"{r['ratio_derivatives_vs_gsplat']:.2f}x | {r['ratio_rgb_vs_gsplat']:.2f}x | "
              f"{st['prepass']:.2f} / {st['kernel_derivatives']:.2f} | {r['plenoci_view_ms']:.1f} | "
              f"{r['ratio_plenoci_vs_gsplat']:.2f}x | {m['gsplat']:.0f} / {m['ours_derivatives']:.0f} / {m['plenoci']:.0f} |")
    print(f"GPU: {info['gpu']}, torch {info['torch']}, gsplat {info['gsplat']}, {info['date']}")
    if args.out:
        args.out.write_text(json.dumps(info, indent=2))


if __name__ == "__main__":
    main()
