"""Copy trained runs with their instance ids re-clustered under another clustering setting (issue 10, item 1).

Training does not depend on the clustering: the ids are computed from the trained Gaussians and features when a
checkpoint is saved. So a clustering change can be scored on the very same models, with no training noise: this
script copies every run of ``--src`` (a ``score_pairs.py --out`` folder's ``runs/``) to ``--dest/runs/``, with
``_model.instance_ids`` re-clustered by `plenoci_ns.splat.instance.cluster_instances` (the run's saved clustering
config with ``--set`` applied; with ``merge_by_masks`` the masks are the run's own training masks, read from the
capture's mask cache) and the config.yml recording the setting. ``score_pairs.py --reuse-runs --out <dest>`` then
diffs and scores them.

    python benchmarks/recluster_runs.py --src /tmp/calib/runs --dest /tmp/calib_masks --set merge_by_masks=True
"""

from __future__ import annotations

import argparse
import fnmatch
import os
import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from _report import pin_cpu_kernels

pin_cpu_kernels()  # before torch is imported: the same CPU kernels on every machine (the scoring scripts do the same)


def parse_value(cur, text: str):
    """``text`` as the type of the field's current value ``cur`` (None: a float, or 'none')."""
    if cur is None:
        return None if text.lower() == "none" else float(text)
    if isinstance(cur, bool):
        if text.lower() not in ("1", "0", "true", "false", "yes", "no"):
            raise SystemExit(f"--set: {text!r} is not a boolean")
        return text.lower() in ("1", "true", "yes")
    return type(cur)(text)


def apply_sets(ccfg, sets):
    """(``ccfg`` with the ``FIELD=VALUE`` texts of ``sets`` applied, {field: new value})."""
    changes = {}
    for kv in sets:
        k, v = kv.split("=", 1)
        if not hasattr(ccfg, k):
            raise SystemExit(f"--set {kv}: InstanceClusteringConfig has no field {k}")
        changes[k] = parse_value(getattr(ccfg, k), v)
    return replace(ccfg, **changes), changes


def recluster_one(c: Path, src: Path, dest: Path, sets) -> str:
    """Copy the run of ``c`` (its config.yml) under ``dest/runs`` with re-clustered ids; returns a log line."""
    import torch

    from plenoci_ns.change.run import open_run
    from plenoci_ns.eval.instances import recluster_run
    from plenoci_ns.render.gaussians import INSTANCE_IDS_KEY

    t0 = time.time()
    m = open_run(c)
    ccfg, changes = apply_sets(m.trainer_config.pipeline.model.clustering, sets)
    # the mask votes render on the GPU where there is one (the checkpoint loads on the CPU, where 'auto' would pick
    # the compiled CPU renderer: built on first use in every worker, and slow at 20k Gaussians)
    g = m.gaussians.to("cuda" if torch.cuda.is_available() else "cpu")
    ids = recluster_run(g, m.trainer_config, ccfg).cpu()
    dst = dest / "runs" / c.parent.relative_to(src)
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(c.parent, dst)
    ck = m.ckpt_path
    new_ck = dst / Path(ck).resolve().relative_to(c.parent.resolve())
    state = torch.load(ck, map_location="cpu", weights_only=False)
    state["pipeline"][INSTANCE_IDS_KEY] = ids.to(state["pipeline"][INSTANCE_IDS_KEY].device)
    torch.save(state, new_ck)
    text = (dst / "config.yml").read_text()
    for k, v in changes.items():  # record the setting the ids were made with (the YAML of the dataclass)
        old_line = f"{k}: {str(getattr(m.trainer_config.pipeline.model.clustering, k)).lower()}"
        new_line = f"{k}: {str(v).lower()}"
        if old_line in text:
            text = text.replace(old_line, new_line, 1)
        else:
            text += f"# recluster_runs.py: clustering.{k} = {v}\n"
    (dst / "config.yml").write_text(text)
    old = m.gaussians.instance_ids
    return (f"[recluster] {c.parent.relative_to(src)}: {int(old.max()) + 1} -> {int(ids.max()) + 1} instances, "
            f"{time.time() - t0:.1f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", type=Path, required=True, help="folder of runs (<name>/plenoci-splat/<stamp>/config.yml)")
    ap.add_argument("--dest", type=Path, required=True, help="new --out folder; the runs go to DEST/runs/")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="InstanceClusteringConfig field to change (repeatable), e.g. merge_by_masks=True")
    ap.add_argument("--only", nargs="*", default=None, metavar="PATTERN",
                    help="re-cluster only the runs whose name (the folder under --src) matches one of these shell "
                         "patterns, e.g. 'test_*' (default: all)")
    ap.add_argument("--jobs", type=int, default=1, help="runs re-clustered at once (separate processes; default 1)")
    ap.add_argument("--overwrite", action="store_true", help="replace runs already in DEST/runs")
    args = ap.parse_args(argv)
    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    from plenoci_ns.splat.instance import InstanceClusteringConfig

    apply_sets(InstanceClusteringConfig(), args.set)  # a wrong --set fails here, before any run is opened
    configs = sorted(c for c in args.src.glob("*/plenoci-splat/*/config.yml")
                     if any((c.parent / "nerfstudio_models").glob("*.ckpt")))
    if args.only is not None:
        configs = [c for c in configs if any(fnmatch.fnmatch(c.relative_to(args.src).parts[0], p) for p in args.only)]
    if not configs:
        raise SystemExit(f"{args.src}: no trained runs (*/plenoci-splat/*/config.yml with a checkpoint)"
                         + (f" matching --only {' '.join(args.only)}" if args.only is not None else ""))
    for c in configs:
        dst = args.dest / "runs" / c.parent.relative_to(args.src)
        if dst.exists() and not args.overwrite:
            raise SystemExit(f"{dst} exists: pass --overwrite to replace it")
    if args.jobs <= 1:
        for c in configs:
            print(recluster_one(c, args.src, args.dest, args.set), flush=True)
        return 0
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn, not fork: the parent may hold a CUDA context (gsplat renders the mask votes on the GPU machine)
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(recluster_one, c, args.src, args.dest, args.set) for c in configs]
        for f in futs:
            print(f.result(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
