"""Instance layer against the ground-truth instance maps of trained runs (issue 10, item 1).

For each run (a plenoci-splat config.yml trained on a capture that has per-frame ``instance_path`` maps, e.g.
``ns-plenoci-synth`` data): per-object purity and recall of the checkpoint's instance ids, the share of the largest
instance, and whether an object was merged into the background instance; with ``--recluster`` also the same for
the ids that the current clustering (plenoci_ns.splat.instance, the run's clustering config) gives on the
checkpoint's Gaussians and features, so a clustering change can be measured without retraining.

    python benchmarks/bench_instances.py --runs outputs/*/plenoci-splat/*/config.yml --recluster --report out/
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from _report import pin_cpu_kernels, publish, stamp

pin_cpu_kernels()  # before torch is imported: the same CPU kernels on every machine


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, nargs="+", required=True, help="config.yml of trained plenoci-splat runs")
    ap.add_argument("--split", default="train", choices=("train", "test"), help="views whose maps vote (default train)")
    ap.add_argument("--recluster", action="store_true", help="also score the current clustering of the same features")
    ap.add_argument("--report", type=Path, default=None, help="folder for instances.md / instances.json")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="--recluster with this InstanceClusteringConfig field changed (repeatable), e.g. "
                         "merge_by_masks=True")
    args = ap.parse_args(argv)
    os.environ.setdefault("TORCH_FORCE_NO_WEIGHTS_ONLY_LOAD", "1")
    import torch

    from plenoci_ns.change.run import open_run
    from plenoci_ns.eval.instances import (background_ids_of_pair, evaluate_run_instances, instance_report,
                                           recluster_run, report_markdown)
    from plenoci_ns.splat.instance import InstanceClusteringConfig
    from recluster_runs import apply_sets

    device, date, cmd = stamp(argv, torch.cuda.is_available())
    dev = "cuda" if torch.cuda.is_available() else "cpu"
    parts, payload = [f"## Instance layer vs ground truth ({device}, {date})", "", f"`{cmd}`", ""], []
    for run in args.runs:
        m = open_run(run)
        g = m.gaussians.to(dev)
        rep = evaluate_run_instances(run, split=args.split, gaussians=g)
        labels = rep.pop("gt_labels")
        title = f"{rep['capture']} ({len(g)} Gaussians, checkpoint ids)"
        parts.append(report_markdown(rep, title))
        entry = {"run": str(run), "checkpoint": rep}
        if args.recluster:
            ccfg = m.trainer_config.pipeline.model.clustering
            # the current defaults (not the possibly older saved ones), with --set applied
            fresh, _ = apply_sets(InstanceClusteringConfig(), args.set)
            ids = recluster_run(g, m.trainer_config, fresh)
            bg, names = background_ids_of_pair(Path(rep["capture"]).parent)
            rep2 = instance_report(ids, labels, bg, names=names)
            parts.append(report_markdown(rep2, f"{rep['capture']} (current clustering)"))
            entry["recluster"] = rep2
            entry["recluster_set"] = list(args.set)
            entry["saved_clustering_config"] = {k: getattr(ccfg, k) for k in vars(ccfg) if not k.startswith("_")}
        payload.append(entry)
    publish("\n".join(parts), args.report, "instances.md", "instances.json", payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
