"""A/B timing of the compiled CPU backend between two checkouts (e.g. main and a branch), alternating in one process.

    OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE python benchmarks/bench_cpu_ab.py \
        --trees /path/to/base /path/to/new --case 160x120:20000 --procs 3 --rounds 8 --reps 5 --out ab.json

Each of ``--procs`` worker processes loads both checkouts' ``plenoci_ns`` side by side (each as its own package,
``plenoci_ab0`` / ``plenoci_ab1``, with its own extension build: a checkout's extension builds on its first use and
is cached), builds the renderer benchmarks' random scene and camera (``_bench_scene.py``: plain tensors and arguments, so both
checkouts render the same scene), warms both up, then runs ``--rounds`` rounds: per round and measure, ``--reps`` calls with one
checkout, then with the other (the order alternates between rounds), timed as process CPU time (all threads; run
with one thread on a shared machine) and wall time. Alternating inside one process puts both checkouts under the
same process state (this VM's timings differ by up to 1.5x between processes of identical code).

- ``fwd``: ``render(..., derivatives=True, backend="cpu")`` under ``torch.no_grad()``;
- ``step``: a training step as ``bench_cpu_backend.train_step`` (forward of rgb/alpha/depth_z with autograd on every
  parameter, then ``backward()`` of ``_bench_scene.step_loss``).

Reported per checkout and measure: the median over all calls, and the median over (process, round) of the ratio of
the round's medians, new / base. The workers check that both checkouts give the same outputs and gradients (max abs
differences in the JSON), so two checkouts that render different things are noticed.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

HERE = Path(__file__).resolve()
sys.path.insert(0, str(HERE.parent))
from _bench_scene import CAMERA, PARAMS, scene_tensors, step_loss  # noqa: E402  (plain tensors: checkout-independent)


def load_tree(tree: Path, alias: str):
    """``tree``'s plenoci_ns imported as the package ``alias`` (its modules import each other relatively); returns
    its ``render`` subpackage with the CPU backend's extension built or loaded."""
    spec = importlib.util.spec_from_file_location(alias, tree / "plenoci_ns" / "__init__.py",
                                                  submodule_search_locations=[str(tree / "plenoci_ns")])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[alias] = mod
    spec.loader.exec_module(mod)
    rnd = importlib.import_module(f"{alias}.render")
    cpu = importlib.import_module(f"{alias}.render.cpu")
    assert Path(cpu.KERNEL_DIR).resolve().is_relative_to(tree.resolve()), cpu.KERNEL_DIR
    err = cpu.build_error()
    if err is not None:
        raise SystemExit(f"{tree}: the CPU backend does not build: {err}")
    return rnd


def measures_of(rnd, tensors: dict, W: int, H: int, target):
    """{"fwd": fn, "step": fn} of one checkout's render package; fn() returns the outputs (fwd) or gradients."""
    g0 = rnd.Gaussians(**tensors)
    c = CAMERA
    cam = rnd.Camera.look_at(c["eye"], c["target"], c["up"], width=W, height=H, fov_deg=c["fov_deg"])

    def fwd():
        with torch.no_grad():
            return rnd.render(g0, cam, derivatives=True, backend="cpu")

    def step():
        ps = {k: v.detach().clone().requires_grad_(True) for k, v in tensors.items()}
        out = rnd.render(rnd.Gaussians(**ps), cam, backend="cpu", scale_eps=1e-3)
        step_loss(out, target).backward()
        return {k: v.grad for k, v in ps.items()}

    return {"fwd": fwd, "step": step}


def worker(trees, case: str, rounds: int, reps: int, warmup: int, names) -> dict:
    """Both checkouts in this process, alternating; returns per checkout and measure the seconds of every call,
    grouped by round, and the agreement of their outputs."""
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    size, n = case.split(":")
    W, H = (int(v) for v in size.split("x"))
    tensors = scene_tensors(int(n))
    rnds = [load_tree(t, f"plenoci_ab{k}") for k, t in enumerate(trees)]
    first = measures_of(rnds[0], tensors, W, H, None)["fwd"]()
    target = first["rgb"].detach().flip(1)
    ms = [measures_of(r, tensors, W, H, target) for r in rnds]
    outs = [m["fwd"]() for m in ms]
    grads = [m["step"]() for m in ms]
    agree = {f"fwd_{k}": float((outs[0][k].double() - outs[1][k].double()).abs().max())
             for k in ("rgb", "alpha", "depth", "dL")}
    agree["fwd_n_contrib_equal"] = bool(torch.equal(outs[0]["n_contrib"], outs[1]["n_contrib"]))
    agree.update({f"grad_{k}_rel": float((grads[0][k] - grads[1][k]).norm() / grads[1][k].norm().clamp_min(1e-30))
                  for k in PARAMS})
    res = {"threads": torch.get_num_threads(), "agreement": agree,
           "times": [{k: {"cpu_s": [], "wall_s": []} for k in names} for _ in trees]}
    for name in names:
        for m in ms:
            for _ in range(warmup):
                m[name]()
    for r in range(rounds):
        for name in names:
            for k in ((0, 1) if r % 2 == 0 else (1, 0)):
                fn = ms[k][name]
                cs, ws = [], []
                for _ in range(reps):
                    t, c = time.perf_counter(), time.process_time()
                    fn()
                    ws.append(time.perf_counter() - t)
                    cs.append(time.process_time() - c)
                res["times"][k][name]["cpu_s"].append(cs)
                res["times"][k][name]["wall_s"].append(ws)
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trees", nargs=2, type=Path, metavar=("BASE", "NEW"), required=True,
                    help="two checkouts to compare")
    ap.add_argument("--case", default="160x120:20000", help="WxH:N (default 160x120:20000)")
    ap.add_argument("--procs", type=int, default=3, help="worker processes, one after the other")
    ap.add_argument("--rounds", type=int, default=8, help="alternations per process")
    ap.add_argument("--reps", type=int, default=5, help="calls per checkout, measure and round")
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--measures", nargs="+", default=["fwd", "step"], choices=["fwd", "step"])
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)  # internal: one worker, JSON on stdout
    args = ap.parse_args()
    trees = [t.resolve() for t in args.trees]
    if args.worker:
        print(json.dumps(worker(trees, args.case, args.rounds, args.reps, args.warmup, args.measures)))
        return
    procs = []
    for p in range(args.procs):
        cmd = [sys.executable, str(HERE), "--worker", "--trees", *map(str, trees), "--case", args.case,
               "--rounds", str(args.rounds), "--reps", str(args.reps), "--warmup", str(args.warmup),
               "--measures", *args.measures]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            raise SystemExit(f"worker failed:\n{run.stderr[-4000:]}")
        procs.append(json.loads(run.stdout.strip().splitlines()[-1]))
        t = procs[-1]["times"]
        print(f"process {p}: " + "; ".join(
            f"{k} base {statistics.median(sum(t[0][k]['cpu_s'], [])) * 1e3:.1f} / new "
            f"{statistics.median(sum(t[1][k]['cpu_s'], [])) * 1e3:.1f} ms CPU" for k in args.measures), flush=True)
    summary = {}
    for k in args.measures:
        row = {}
        for side, name in ((0, "base"), (1, "new")):
            for clock in ("cpu_s", "wall_s"):
                row[f"{name}_{clock}_median"] = statistics.median(
                    [v for pr in procs for rr in pr["times"][side][k][clock] for v in rr])
        ratios = [statistics.median(n_) / statistics.median(b_) for pr in procs
                  for b_, n_ in zip(pr["times"][0][k]["cpu_s"], pr["times"][1][k]["cpu_s"])]
        row["ratio_new_over_base_cpu_per_round"] = ratios
        row["ratio_new_over_base_cpu_median"] = statistics.median(ratios)
        q = statistics.quantiles(ratios, n=4) if len(ratios) > 1 else [ratios[0]] * 3
        row["ratio_quartiles"] = [q[0], q[2]]
        summary[k] = row
        print(f"{k}: base {row['base_cpu_s_median'] * 1e3:.1f} ms, new {row['new_cpu_s_median'] * 1e3:.1f} ms CPU "
              f"(medians of {args.procs * args.rounds * args.reps} calls each); new/base median "
              f"{row['ratio_new_over_base_cpu_median']:.3f} (quartiles {q[0]:.3f}-{q[2]:.3f} over "
              f"{len(ratios)} rounds)")
    print("agreement (base vs new): " + json.dumps(procs[0]["agreement"]))
    if args.out:
        args.out.write_text(json.dumps({"case": args.case, "trees": [str(t) for t in trees], "procs": args.procs,
                                        "rounds": args.rounds, "reps": args.reps, "warmup": args.warmup,
                                        "threads": procs[0]["threads"], "date": time.strftime("%Y-%m-%d %H:%M:%S"),
                                        "summary": summary, "workers": procs}, indent=2))


if __name__ == "__main__":
    main()
