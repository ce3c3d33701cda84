"""Does an occlusion test change ``EvidenceConfig.min_other_views``? (issue 10, a departure left open)

``evidence.views_containing`` counts, per primitive, the other capture's training views whose image the primitive's
centre projects into, without testing occlusion: an upper bound on the views that saw it. This script re-pools the
saved evidence of finished diffs (``ns-plenoci-diff`` outputs: ``evidence.pt`` holds every ray, so nothing is rendered
again but depth) with an occlusion-aware count instead, and scores each pair at the global preset exactly as
ns-plenoci-calibrate does (``grid.PairData.evaluate``: gating, grouping, masks through the coverage renders).

Occlusion-aware count: a view counts when the centre projects inside the image and is not behind the primitive's
own model, rendered from that view (``depth_z`` of the compiled CPU renderer), by more than ``tol`` of that depth:
``z <= D (1 + tol)``, or the rendered alpha there is below 0.5 (nothing in front). The own model is used, not the
other one: the question is whether the other capture's cameras had an unobstructed line of sight to this place.

    python benchmarks/occlusion_other_views.py --pairs /work/wt/suite160/calib \
        --diffs /tmp/s13/calib160/diff_reused_fallback_chroma_weight-4.0 --k 1 2 3 5 --tol 0.05 0.2 --report <dir>

``--diffs`` holds ``<pair>_plenoci`` folders (benchmarks/score_pairs.py writes them). Calib split only.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _report import publish, stamp  # noqa: E402
from plenoci_ns.change.evidence import views_containing  # noqa: E402
from plenoci_ns.change.gating import Thresholds  # noqa: E402
from plenoci_ns.change.instance_check import preset_instance_check  # noqa: E402
from plenoci_ns.change.run import eval_and_sample_cameras, load_model  # noqa: E402
from plenoci_ns.render import render  # noqa: E402
from plenoci_ns.scripts.calibrate import _given_diffs, _pair_names, _run_ref, load_pair  # noqa: E402


def occluded_counts(g, cams, tols):
    """{tol: [N] int64}: per primitive of ``g``, the views of ``cams`` that see its centre unoccluded (docstring)."""
    pts = g.means.detach().double()
    out = {t: torch.zeros(len(pts), dtype=torch.long) for t in tols}
    for cam in cams:
        r = render(g, cam, backend="cpu")
        D, A = r["depth_z"][..., 0].double(), r["alpha"][..., 0].double()
        c = cam.to(dtype=pts.dtype)
        p = (pts - c.origin) @ c.rotation_cv()
        z = p[:, 2]
        zs = z.clamp_min(1e-9)
        u, v = c.fx * p[:, 0] / zs + c.cx, c.fy * p[:, 1] / zs + c.cy
        inside = (z > 1e-9) & (u >= 0) & (u < c.width) & (v >= 0) & (v < c.height)
        ui, vi = u.clamp(0, c.width - 1).long(), v.clamp(0, c.height - 1).long()
        d, a = D[vi, ui], A[vi, ui]
        for t in tols:
            out[t] += (inside & ((a < 0.5) | (z <= d * (1 + t)))).long()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pairs", type=Path, required=True, help="a suite split folder (its pairs' ground truth)")
    ap.add_argument("--diffs", type=Path, required=True, help="the folder of the pairs' <pair>_plenoci diff outputs")
    ap.add_argument("--k", type=int, nargs="+", default=[1, 2, 3, 5], help="min_other_views values to score")
    ap.add_argument("--tol", type=float, nargs="+", default=[0.05, 0.2], help="relative depth tolerances")
    ap.add_argument("--report", type=Path, required=True)
    args = ap.parse_args()
    t_start = time.time()
    th, ic = Thresholds(), preset_instance_check()  # the global preset, as the diffs ran
    rows = []
    for name in _pair_names(args.pairs):
        pd, _, rep = load_pair(name, args.pairs / name, _given_diffs(args.diffs, name), "cpu", "auto")
        m0, m1 = load_model(_run_ref(Path(rep["before"]), "before")), load_model(_run_ref(Path(rep["after"]), "after"))
        cams = eval_and_sample_cameras(m1, 1, before=m0).train_cams  # (before's, after's) training views
        plain = (views_containing(pd.g0.means.detach(), cams[1]), views_containing(pd.g1.means.detach(), cams[0]))
        occ = (occluded_counts(pd.g0, cams[1], args.tol), occluded_counts(pd.g1, cams[0], args.tol))
        base_cfg, base_views = pd.saved.evidence_config, pd.saved.other_views
        row = {"pair": name, "kind": pd.kind,
               "unseen_share": {"plain": [float((c == 0).double().mean()) for c in plain],
                                **{str(t): [float((o[t] == 0).double().mean()) for o in occ] for t in args.tol}}}
        for k in args.k:
            for key in ["plain"] + args.tol:
                pd.saved.other_views = plain if key == "plain" else (occ[0][key], occ[1][key])
                pd.saved.evidence_config = dataclasses.replace(base_cfg, min_other_views=k)
                pd._pooled.clear(), pd._memo.clear(), pd._soft.clear()  # the caches do not key on these
                r = pd.evaluate(th, pd.saved.plenoci_config["tau2"], pd.saved.plenoci_config["temperature"],
                                base_cfg.rgb_error, ic["max_largest_share"], ic["split_large_share"])
                row[f"k{k} {key}"] = r.get("miou") if pd.kind == "change" else r["fpr_pct"]
        pd.saved.evidence_config, pd.saved.other_views = base_cfg, base_views
        rows.append(row)
        print(name, {k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items() if k.startswith("k")},
              flush=True)
    cols = [f"k{k} {key}" for k in args.k for key in ["plain"] + args.tol]
    device, date, cmd = stamp(None, False)
    lines = [f"# min_other_views with and without an occlusion test ({date}, {device}, {time.time() - t_start:.0f} s)",
             "", f"`{cmd}`", "",
             f"pairs `{args.pairs}`, diffs `{args.diffs}`; global preset; tol = relative depth tolerance", "",
             "| setting | mean mIoU (change pairs) | max FPR % (no-change pairs) |", "|---|---|---|"]
    summary = {}
    for c in cols:
        m = [r[c] for r in rows if r["kind"] == "change"]
        f = [r[c] for r in rows if r["kind"] == "no-change"]
        summary[c] = {"miou": float(np.mean(m)) if m else None, "max_fpr_pct": float(max(f)) if f else None}
        lines.append(f"| {c} | {summary[c]['miou']:.4f} | {summary[c]['max_fpr_pct']:.4f} |")
    lines += ["", "| pair | primitives with no view of the other capture (before / after): plain | "
              + " | ".join(f"tol {t}" for t in args.tol) + " |", "|---|---|" + "---|" * len(args.tol)]
    for r in rows:
        u = r["unseen_share"]
        lines.append(f"| {r['pair']} | " + " | ".join(f"{a:.3f} / {b:.3f}" for a, b in
                                                      [u["plain"]] + [u[str(t)] for t in args.tol]) + " |")
    publish("\n".join(lines), args.report, "occlusion_other_views.md", "occlusion_other_views.json",
            {"rows": rows, "summary": summary, "command": cmd, "date": date, "device": device})


if __name__ == "__main__":
    main()
