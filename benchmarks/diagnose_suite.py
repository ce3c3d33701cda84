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

Several diff sets at once (``--sets TAG=PAIRS=DIFFS``, as ``fit_gate.py`` takes them: a name, a folder of pairs
``<pair>/before|after`` and the folder of their PlenoCI diffs ``<pair>_plenoci``; pairs without a diff there are
left out) are diagnosed into ``<report>/<tag>/<pair>/`` and summed up together, e.g. every calib set scored so far:

    python benchmarks/diagnose_suite.py --sets c41=/work/wt/calib2041/calib=<score_pairs --out>/diff ... --report <dir>

Beside the tables above, the summary gives (``instance_layer_by_shape``, ``false_alarms_by_object``,
``near_misses``):

- the instance layer against the ground-truth instance maps, per object shape: objects not ok, and why (purity,
  recall, merged into the background), and the models with every object ok;
- false-alarm pixels by the ground-truth object they fall on, by its material (or ground, wall, ...);
- the near misses: instances that the truth calls changed or unchanged, whose one failed gate at the global preset
  (``configs/change.yaml``; psi, phi, the colour and shading tests pass) is the score, in ``[--near-score,
  tau_inst)``, tabulated by anchor count -- the margin a lower score threshold has.

An instance's statistics do not depend on the thresholds; whether it was marked comes from each diff's own preset
(``report.json``), so diffs written under an older preset are diagnosed at that preset.

Diagnosis only reads the diff and renders: it changes nothing the diff wrote.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish, stamp  # noqa: E402 - the benchmarks folder is not a package

from plenoci_ns.change.gating import InstanceDecision, Thresholds  # noqa: E402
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


def _shape(name: str) -> str:
    """An object's shape from its suite name ``<material>[_textured]_<shape>_<id>``."""
    parts = str(name).split(" [")[0].split("_")
    return parts[-2] if len(parts) >= 3 else parts[0]


def _material(name: str) -> str:
    """The first word of a ground-truth object's name: its material, or ground / wall / platform / rug."""
    return str(name).split(" [")[0].split("_")[0]


def instance_layer_by_shape(diagnoses: list) -> dict:
    """Per object shape over the models of ``diagnoses`` (diagnosis dicts): objects scored, not ok, and why
    (``purity`` / ``recall`` under 0.8, ``merged`` into the background, joined with +); and the models with every
    scored object ok. Models without ground-truth instance maps are left out."""
    shapes: dict = {}
    models = all_ok = 0
    for res in diagnoses:
        q = res.get("gaussian_instance_quality") or {}
        if not q.get("available"):
            continue
        for side in ("before", "after"):
            objs = [o for o in q[side]["objects"] if o.get("scored")]
            models += 1
            all_ok += all(o["ok"] for o in objs)
            for o in objs:
                row = shapes.setdefault(_shape(o["name"]), Counter())
                row["objects"] += 1
                if not o["ok"]:
                    why = [w for w, bad in (("purity", o["purity"] < 0.8), ("recall", o["recall"] < 0.8),
                                            ("merged", o["merged_into_background"])) if bad]
                    row["not_ok"] += 1
                    row["+".join(why) or "other"] += 1
    return {"models": models, "models_all_ok": all_ok, "shapes": {k: dict(v) for k, v in sorted(shapes.items())}}


def false_alarms_by_object(diagnoses: list) -> dict:
    """False-alarm pixels (evaluation views) summed by the material of the ground-truth object they fall on."""
    fa = Counter()
    for res in diagnoses:
        for o in res.get("objects", []):
            if o.get("false_alarm_px"):
                fa[_material(o["name"])] += int(o["false_alarm_px"])
    return dict(fa.most_common())


ANCHOR_BINS = (0, 20, 50, 100)


_DECISION_FIELDS = tuple(f.name for f in dataclasses.fields(InstanceDecision))
NEAR_RULE_KEYS = ("tau_inst", "tau_anc", "tau_phi", "tau_colour", "tau_shade", "tau_vac")


def near_misses(rows: list, near_score: float, th: Thresholds) -> dict:
    """Instances with anchors whose one failed gate at ``th`` is the score (``InstanceDecision.failed_gates``, the
    gates the diff applies: psi, phi, the colour and shading tests with their vacancy exemption, ...) and that score
    at least ``near_score``. ``rows``: the diagnoses' instance rows (with ``tag`` and ``pair`` added). Returns the
    rows and, per anchor-count bin (``ANCHOR_BINS``), how many the truth calls changed (and their changed pixels) or
    unchanged (and their pixels)."""
    def score_only(r):
        d = InstanceDecision(**{k: r[k] for k in _DECISION_FIELDS if k in r})
        return d.failed_gates(th) == ["score < tau_inst"]
    near = [r for r in rows if r["n_anchors"] > 0 and r["truth_changed"] is not None and r["score"] >= near_score
            and score_only(r)]
    bins = []
    for lo, hi in zip(ANCHOR_BINS, ANCHOR_BINS[1:] + (None,)):
        b = [r for r in near if r["n_anchors"] >= lo and (hi is None or r["n_anchors"] < hi)]
        ch = [r for r in b if r["truth_changed"]]
        un = [r for r in b if not r["truth_changed"]]
        bins.append({"anchors": f"{lo}-{hi - 1}" if hi else f">= {lo}", "changed": len(ch),
                     "changed_gt_px": sum(r["eval_gt_changed_px"] for r in ch), "unchanged": len(un),
                     "unchanged_px": sum(r["eval_px"] for r in un)})
    keep = ("tag", "pair", "model", "instance", "n_primitives", "n_anchors", "score", "psi", "phi", "colour",
            "shading", "vacancy", "eval_px", "eval_gt_changed_px", "truth_changed")
    return {"rule": {"near_score": near_score, **{k: getattr(th, k) for k in NEAR_RULE_KEYS}}, "bins": bins,
            "instances": [{k: r.get(k) for k in keep} for r in near]}


def _set_items(specs: list) -> list:
    """(label, pair folder, diff folder, changes) of every pair of ``--sets`` TAG=PAIRS=DIFFS with a PlenoCI diff."""
    items = []
    for spec in specs:
        parts = spec.split("=")
        if len(parts) != 3:
            raise SystemExit(f"[diagnose_suite] --sets {spec!r}: expected TAG=PAIRS=DIFFS")
        tag, pairs, diffs = parts[0], Path(parts[1]), Path(parts[2])
        if not pairs.is_dir() or not diffs.is_dir():
            raise SystemExit(f"[diagnose_suite] --sets {spec}: {pairs if not pairs.is_dir() else diffs} is not a folder")
        found = 0
        for p in sorted(q for q in pairs.iterdir() if (q / "pair.json").is_file()):
            diff = diffs / f"{p.name}_plenoci"
            if not (diff / "report.json").is_file():
                continue
            info = json.loads((p / "pair.json").read_text())
            changes = "; ".join(f"{c['op']} {c['object']}" for c in info.get("changes", [])) or "none"
            items.append((f"{tag}/{p.name}", p, diff, changes))
            found += 1
        if not found:
            raise SystemExit(f"[diagnose_suite] --sets {spec}: no pair of {pairs} has a PlenoCI diff in {diffs}")
    return items


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", type=Path, default=None)
    ap.add_argument("--split", choices=("calib", "test"), default=None)
    ap.add_argument("--scored", type=Path, default=None, help="the --out folder of score_pairs.py --suite")
    ap.add_argument("--sets", nargs="+", default=None, metavar="TAG=PAIRS=DIFFS",
                    help="instead of --suite/--split/--scored: diff sets as fit_gate.py takes them (module docstring)")
    ap.add_argument("--near-score", type=float, default=0.06,
                    help="lower end of the near misses' score band [near_score, tau_inst) (default 0.06)")
    ap.add_argument("--diff-dir", default="diff", help="subfolder of --scored holding the diffs (diff, diff_reused, ...)")
    ap.add_argument("--report", type=Path, required=True)
    ap.add_argument("--only", nargs="*", default=None, help="pair names (default: every pair of the split)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--overwrite", action="store_true", help="replace existing per-pair diagnoses in --report")
    args = ap.parse_args(argv)
    if args.sets is not None:
        if args.suite or args.split or args.scored:
            ap.error("give either --sets or --suite/--split/--scored")
        items = [it for it in _set_items(args.sets) if not args.only or it[1].name in args.only]
        title = f"{len(args.sets)} diff sets"
    else:
        if not (args.suite and args.split and args.scored):
            ap.error("give --suite, --split and --scored (or --sets)")
        try:
            suite = validate_suite(args.suite, [args.split])
        except SuiteError as e:
            raise SystemExit(f"[diagnose_suite] {e}") from e
        pairs = [p for p in suite.pairs(args.split) if not args.only or p.name in args.only]
        missing = [p.name for p in pairs if not (args.scored / args.diff_dir / f"{p.name}_plenoci" / "report.json").is_file()]
        if missing:
            raise SystemExit(f"[diagnose_suite] no PlenoCI diff for {missing} in {args.scored / args.diff_dir} "
                             "(run benchmarks/score_pairs.py --suite first, or pass --diff-dir)")
        items = []
        for p in pairs:
            info = pair_summary(p)
            items.append((p.name, p.path, args.scored / args.diff_dir / f"{p.name}_plenoci",
                          "; ".join(info["changes"]) or info["change_type"]))
        title = f"{args.split} split"
    rows, objs, causes, diagnoses, inst_rows = [], [], Counter(), [], []
    stats = {True: {"score": [], "psi": []}, False: {"score": [], "psi": []}}
    t0 = time.time()
    for name, pair_dir, diff, changes in items:
        out = args.report / name
        paths = json.loads((diff / "report.json").read_text()).get("instance_path") or []
        if any(q.get("path") == "pairwise2d" for q in paths):  # no evidence: the 2D baseline's masks were written
            why = "; ".join(f"{q['model']}: {q['reason']}" for q in paths)
            print(f"[diagnose_suite] {name}: 2D fallback ran ({why}); not diagnosed", flush=True)
            rows.append({"pair": name, "changes": changes, "fallback": why})
            continue
        if out.exists() and not args.overwrite:
            res = json.loads((out / "diagnosis.json").read_text())
            print(f"[diagnose_suite] {name}: reusing {out}", flush=True)
        else:
            gt = pair_dir / "after" / "change"
            res = diagnose(diff, gt if gt.is_dir() else pair_dir / "after", out, device=args.device,
                           overwrite=args.overwrite, log=lambda s: None)
            print(f"[diagnose_suite] {name}: {res['seconds']:.0f} s", flush=True)
        diagnoses.append(res)
        inst_rows += [{"tag": name.split("/")[0] if "/" in name else "", "pair": name.split("/")[-1], **r}
                      for r in res["instances"]]
        tot = res["totals"]
        causes.update(res["miss_causes"])
        for r in res["instances"]:
            if r["truth_changed"] is not None and r["n_anchors"] > 0:
                stats[bool(r["truth_changed"])]["score"].append(r["score"])
                stats[bool(r["truth_changed"])]["psi"].append(r["psi"])
        rows.append({"pair": name, "changes": changes, "gt_changed_px": tot.get("gt_changed_px", 0),
                     "hit_px": tot.get("hit_px", 0), "miss_px": tot.get("miss_px", 0),
                     "false_alarm_px": tot.get("false_alarm_px", 0), "scored_px": tot.get("scored_px", 0),
                     "edge_ray_coverage_of_gt": res.get("edge_ray_coverage_of_gt"),
                     "miss_causes": res["miss_causes"], "instance_verdicts": res["instance_verdicts"],
                     "largest_instance_share": res["largest_instance_share"]})
        objs += [{"pair": name, **o} for o in object_rows(res)]
    gpu, date, cmd = stamp(argv, False)
    L = [f"device: {gpu}; date: {date}; {time.time() - t0:.0f} s", f"command: `{cmd}`", "",
         f"### Per pair ({title})", "",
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
    layer = instance_layer_by_shape(diagnoses)
    L += ["", f"### The instance layer per shape ({layer['models']} models, {layer['models_all_ok']} with every object ok)",
          "", "| shape | objects | not ok | purity only | recall only | purity + recall | merged (with any) |",
          "|---|---|---|---|---|---|---|"]
    for shape, c in layer["shapes"].items():
        merged = sum(v for k, v in c.items() if "merged" in k)
        L.append(f"| {shape} | {c.get('objects', 0)} | {c.get('not_ok', 0)} | {c.get('purity', 0)} | "
                 f"{c.get('recall', 0)} | {c.get('purity+recall', 0)} | {merged} |")
    fa = false_alarms_by_object(diagnoses)
    L += ["", "### False-alarm pixels by the ground-truth object they fall on", ""]
    L += [f"- {k}: {v}" for k, v in fa.items()] or ["- none"]
    near = None
    if diagnoses:
        # the global preset now: the statistics do not depend on it
        near = near_misses(inst_rows, args.near_score, Thresholds())
        L += ["", f"### Near misses: psi, phi, colour and shading passed, score in [{args.near_score}, tau_inst) "
              f"(the global preset's thresholds: {near['rule']})", "",
              "| anchors | changed (GT changed px) | unchanged (px) |", "|---|---|---|"]
        L += [f"| {b['anchors']} | {b['changed']} ({b['changed_gt_px']}) | {b['unchanged']} ({b['unchanged_px']}) |"
              for b in near["bins"]]
    publish("\n".join(L), args.report, "diagnose_suite.md", "diagnose_suite.json",
            {"device": gpu, "date": date, "command": cmd, "pairs": rows, "objects": objs, "miss_causes": dict(causes),
             "instance_stats": {("changed" if k else "unchanged"): v for k, v in stats.items()},
             "instance_layer_by_shape": layer, "false_alarms_by_object": fa, "near_misses": near})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
