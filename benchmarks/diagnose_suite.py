"""Stage diagnostics over a whole suite split (issue 10 item 3): ``ns-plenoci-eval --diagnose`` on every PlenoCI
diff that ``score_pairs.py --suite`` wrote, then one summary of where the misses and false alarms come from.

    python benchmarks/diagnose_suite.py --suite <suite> --split calib --scored <score_pairs --out> --report <dir>

For each pair of the split, the PlenoCI diff ``<scored>/<diff_dir>/<pair>_plenoci`` is diagnosed against
``<suite>/<split>/<pair>/after/change`` (``plenoci_ns.eval.diagnose.diagnose``; written to ``<report>/<pair>/``,
pictures included). The summary (``diagnose_suite.md`` / ``.json``) has:

- per pair: ground-truth changed pixels, hits, misses, false alarms, the two main miss causes, instance verdicts;
- per changed ground-truth object (the suite's own change list): its shape and material, changed pixels found,
  edge-ray coverage, the instance that dominates it and that instance's pixel recall/purity, and the gate that
  instance failed -- the stage each miss comes from;
- over all pairs: miss causes in pixels, and the per-instance detection statistics (score, psi) of instances that
  the ground truth says changed vs those it says did not (the margin any threshold on them has).

Diagnosis only reads the diff and renders: it changes nothing the diff wrote.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish, stamp  # noqa: E402 - the benchmarks folder is not a package

from plenoci_ns.data.suite import SuiteError, pair_summary, validate_suite  # noqa: E402
from plenoci_ns.eval.diagnose import diagnose  # noqa: E402


def _q(v, qs=(0.1, 0.5, 0.9)):
    v = [x for x in v if x is not None]
    return [float(np.quantile(v, q)) for q in qs] if v else [None] * len(qs)


def _f(x, d=3):
    return "-" if x is None else (f"{x:.{d}f}" if isinstance(x, float) else str(x))


def object_rows(res: dict) -> list:
    """The diagnosis's per-object rows of the objects the pair changed (diagnose tags their names "[kind/op]" from
    pair.json), with the decision of the instance that dominates each."""
    inst = {(r["model"], r["instance"]): r for r in res["instances"]}
    out = []
    for o in res["objects"]:
        if " [" not in str(o["name"]):
            continue
        d = None
        if o["dominant_instance"]:
            m, i = o["dominant_instance"].split(":")
            d = inst.get((m, int(i)))
        gt = o["gt_changed_px"]
        out.append({
            "object": o["name"], "gt_changed_px": gt, "hit_share": o["hit_px"] / gt if gt else None,
            "edge_rays": o["edge_rays"], "edge_ray_mean_delta": o["edge_ray_mean_delta"],
            "dominant_instance": o["dominant_instance"], "pixel_recall": o["pixel_recall"],
            "pixel_purity": o["pixel_purity"],
            "instance_changed": None if d is None else d["changed"],
            "instance_score": None if d is None else d["score"], "instance_psi": None if d is None else d["psi"],
            "instance_gt_changed_share": None if d is None else d["gt_changed_share"],
            "failed_gates": None if d is None else d["failed_gates"],
        })
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", type=Path, required=True)
    ap.add_argument("--split", choices=("calib", "test"), required=True)
    ap.add_argument("--scored", type=Path, required=True, help="the --out folder of score_pairs.py --suite")
    ap.add_argument("--diff-dir", default="diff", help="subfolder of --scored holding the diffs (diff, diff_reused, ...)")
    ap.add_argument("--report", type=Path, required=True)
    ap.add_argument("--only", nargs="*", default=None, help="pair names (default: every pair of the split)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--overwrite", action="store_true", help="replace existing per-pair diagnoses in --report")
    args = ap.parse_args(argv)
    try:
        suite = validate_suite(args.suite, [args.split])
    except SuiteError as e:
        raise SystemExit(f"[diagnose_suite] {e}") from e
    pairs = [p for p in suite.pairs(args.split) if not args.only or p.name in args.only]
    missing = [p.name for p in pairs if not (args.scored / args.diff_dir / f"{p.name}_plenoci" / "report.json").is_file()]
    if missing:
        raise SystemExit(f"[diagnose_suite] no PlenoCI diff for {missing} in {args.scored / args.diff_dir} "
                         "(run benchmarks/score_pairs.py --suite first, or pass --diff-dir)")
    rows, objs, causes = [], [], Counter()
    stats = {True: {"score": [], "psi": []}, False: {"score": [], "psi": []}}
    t0 = time.time()
    for p in pairs:
        info = pair_summary(p)
        diff = args.scored / args.diff_dir / f"{p.name}_plenoci"
        out = args.report / p.name
        paths = json.loads((diff / "report.json").read_text()).get("instance_path") or []
        if any(q.get("path") == "pairwise2d" for q in paths):  # no evidence: the 2D baseline's masks were written
            why = "; ".join(f"{q['model']}: {q['reason']}" for q in paths)
            print(f"[diagnose_suite] {p.name}: 2D fallback ran ({why}); not diagnosed", flush=True)
            rows.append({"pair": p.name, "changes": "; ".join(info["changes"]) or info["change_type"],
                         "fallback": why})
            continue
        if out.exists() and not args.overwrite:
            res = json.loads((out / "diagnosis.json").read_text())
            print(f"[diagnose_suite] {p.name}: reusing {out}", flush=True)
        else:
            res = diagnose(diff, p.path / "after" / "change", out, device=args.device, overwrite=args.overwrite,
                           log=lambda s: None)
            print(f"[diagnose_suite] {p.name}: {res['seconds']:.0f} s", flush=True)
        tot = res["totals"]
        causes.update(res["miss_causes"])
        for r in res["instances"]:
            if r["truth_changed"] is not None and r["n_anchors"] > 0:
                stats[bool(r["truth_changed"])]["score"].append(r["score"])
                stats[bool(r["truth_changed"])]["psi"].append(r["psi"])
        rows.append({"pair": p.name, "changes": "; ".join(info["changes"]) or info["change_type"], "gt_changed_px": tot.get("gt_changed_px", 0),
                     "hit_px": tot.get("hit_px", 0), "miss_px": tot.get("miss_px", 0),
                     "false_alarm_px": tot.get("false_alarm_px", 0), "scored_px": tot.get("scored_px", 0),
                     "edge_ray_coverage_of_gt": res.get("edge_ray_coverage_of_gt"),
                     "miss_causes": res["miss_causes"], "instance_verdicts": res["instance_verdicts"],
                     "largest_instance_share": res["largest_instance_share"]})
        objs += [{"pair": p.name, **o} for o in object_rows(res)]
    gpu, date, cmd = stamp(argv, False)
    L = [f"device: {gpu}; date: {date}; {time.time() - t0:.0f} s", f"command: `{cmd}`", "",
         f"### Per pair ({args.split} split)", "",
         "| pair | changes | GT changed px | hits | misses | false alarms | edge-ray coverage of GT | main miss causes (px) | instance verdicts |",
         "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "fallback" in r:
            L.append(f"| {r['pair']} | {r['changes']} | 2D fallback ran: {r['fallback']} | | | | | | |")
            continue
        mc = ", ".join(f"{k} {v}" for k, v in Counter(r["miss_causes"]).most_common(2)) or "-"
        iv = " ".join(f"{k} {v}" for k, v in sorted(r["instance_verdicts"].items())) or "-"
        L.append(f"| {r['pair']} | {r['changes']} | {r['gt_changed_px']} | {r['hit_px']} | {r['miss_px']} | "
                 f"{r['false_alarm_px']} | {_f(r['edge_ray_coverage_of_gt'], 2)} | {mc} | {iv} |")
    L += ["", "### Changed objects: which stage loses them", "",
          "| pair | object | GT changed px | share found | edge rays (mean delta) | dominant instance: pixel recall / purity | instance score / psi | instance marked | gates failed |",
          "|---|---|---|---|---|---|---|---|---|"]
    for o in objs:
        L.append(f"| {o['pair']} | {o['object']} | {o['gt_changed_px']} | {_f(o['hit_share'], 2)} | {o['edge_rays']} "
                 f"({_f(o['edge_ray_mean_delta'], 2)}) | {o['dominant_instance']}: {_f(o['pixel_recall'], 2)} / "
                 f"{_f(o['pixel_purity'], 2)} | {_f(o['instance_score'])} / {_f(o['instance_psi'])} | "
                 f"{_f(o['instance_changed'])} | {', '.join(o['failed_gates'] or []) or '-'} |")
    L += ["", "### Miss causes over the split (pixels)", ""]
    L += [f"- {k}: {v}" for k, v in causes.most_common()]
    L += ["", "### Instances with anchors: detection statistics against the truth (10th / 50th / 90th percentile)", "",
          "| truth | instances | score | psi |", "|---|---|---|---|"]
    for truth in (True, False):
        s = stats[truth]
        L.append(f"| {'changed' if truth else 'unchanged'} | {len(s['score'])} | "
                 f"{' / '.join(_f(x) for x in _q(s['score']))} | {' / '.join(_f(x) for x in _q(s['psi']))} |")
    publish("\n".join(L), args.report, "diagnose_suite.md", "diagnose_suite.json",
            {"device": gpu, "date": date, "command": cmd, "pairs": rows, "objects": objs, "miss_causes": dict(causes),
             "instance_stats": {("changed" if k else "unchanged"): v for k, v in stats.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
