"""2D instance masks against the ground-truth instance maps, before any training (issue 10, item 1).

The instance layer of plenoci-splat is trained from per-image masks (``plenoci_ns.splat.masks``): an object that
the masks merge into the floor cannot come out as its own instance. This script scores the masks themselves, on
the training frames of a suite split, for one or more mask settings, so that a mask setting can be chosen on the
calib split without training a model per setting:

    python benchmarks/bench_masks.py --suite <suite> --split calib --set geometric_depth_jump=1.0 \
        --set geometric_depth_jump=0.3 --report <dir>

Per object appearance (a ground-truth object id in one frame, at least ``--min-px`` pixels): the predicted segment
that overlaps it most; purity = overlap / segment size, recall = overlap / the object's labelled pixels (masks leave
a 1 px band at every boundary unlabelled; its share is reported apart); **ok** when both are
>= 0.8; **merged** when that segment's pixels are mostly background or support ids (floor, walls). Figures per
shape (``pair.json`` instance_record: the category's first word, e.g. flat, rod), and the share of unlabelled
object pixels. Masks are computed as training computes them for a frame with a depth map
(``masks.segment_depth_frame``: classical_mode geometric or hybrid) with the settings given; nothing is cached or
written into the suite.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _report import publish, stamp  # noqa: E402
from plenoci_ns.eval.instances import read_instance_map  # noqa: E402
from plenoci_ns.splat.masks import InstanceMaskConfig, relabel, segment_depth_frame  # noqa: E402


def parse_set(text: str, base=None) -> dict:
    """``key=value[,key=value]`` -> overrides of the fields of ``base`` (a config dataclass instance, default
    ``InstanceMaskConfig()``), typed as the field's default (floats / ints / strings); an unknown key is an error."""
    base = InstanceMaskConfig() if base is None else base
    out = {}
    for part in text.split(","):
        k, v = (x.strip() for x in part.split("=", 1))
        if not hasattr(base, k):
            raise SystemExit(f"{text}: {type(base).__name__} has no field {k!r}")
        default = getattr(base, k)
        out[k] = type(default)(v) if default is not None else v
    return out


def score_frame(pred: np.ndarray, gt: np.ndarray, objects: dict, background: set, min_px: int):
    """Per object id visible with >= min_px pixels: (purity, recall, merged, unlabelled share)."""
    rows = []
    for oid in objects:
        obj = gt == oid
        n = int(obj.sum())
        if n < min_px:
            continue
        lab = pred[obj]
        lab = lab[lab >= 0]
        unl = 1.0 - lab.size / n
        if lab.size == 0:
            rows.append((oid, 0.0, 0.0, False, unl))
            continue
        vals, cnt = np.unique(lab, return_counts=True)
        best = int(vals[np.argmax(cnt)])
        seg = pred == best
        ov = int(cnt.max())
        purity, recall = ov / int(seg.sum()), ov / lab.size  # recall among the object's labelled pixels
        bg_share = float(np.isin(gt[seg], list(background)).mean())
        rows.append((oid, purity, recall, bg_share > 0.5, unl))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", type=Path, required=True)
    ap.add_argument("--split", default="calib")
    ap.add_argument("--set", dest="sets", action="append", default=None,
                    help="mask settings to score, key=value[,key=value] of InstanceMaskConfig (repeatable); "
                         "default: the shipped settings only")
    ap.add_argument("--every", type=int, default=4, help="score every n-th training frame of each capture")
    ap.add_argument("--min-px", type=int, default=12, help="objects smaller than this in a frame are not scored")
    ap.add_argument("--report", type=Path, default=None)
    args = ap.parse_args(argv)
    settings = [{}] + [parse_set(s) for s in (args.sets or [])]
    pairs = sorted(p for p in (args.suite / args.split).iterdir() if (p / "pair.json").is_file())
    if not pairs:
        ap.error(f"{args.suite / args.split}: no pairs (folders with pair.json)")
    results = []
    for over in settings:
        cfg = replace(InstanceMaskConfig(), **over)
        per_shape = defaultdict(lambda: {"n": 0, "ok": 0, "merged": 0, "purity": [], "recall": [], "unlabelled": []})
        bg_segments = []  # per frame: segments (>= min_px) that are mostly floor / walls / supports
        t0 = time.time()
        for pair in pairs:
            rec = json.loads((pair / "pair.json").read_text())["instance_record"]
            background = set(rec.get("background_ids", [])) | set(rec.get("support_ids", []))
            objects = {int(k): v for k, v in rec["instances"].items() if v.get("role") == "object"}
            for cap in ("before", "after"):
                meta = json.loads((pair / cap / "transforms.json").read_text())
                intr = (meta["fl_x"], meta["fl_y"], meta["cx"], meta["cy"])
                for fr in meta["frames"][:: args.every]:
                    if "depth_file_path" not in fr or "instance_path" not in fr:
                        continue
                    d = cv2.imread(str(pair / cap / fr["depth_file_path"]), cv2.IMREAD_UNCHANGED)
                    gt = read_instance_map(pair / cap / fr["instance_path"])
                    img = cv2.cvtColor(cv2.imread(str(pair / cap / fr["file_path"])), cv2.COLOR_BGR2RGB)
                    pred = relabel(segment_depth_frame(img, d.astype(np.float64) / 1000.0, intr, cfg),
                                   cfg.min_mask_fraction)
                    segs, scount = np.unique(pred[pred >= 0], return_counts=True)
                    bg_segments.append(sum(1 for sg, c in zip(segs, scount) if c >= args.min_px
                                           and np.isin(gt[pred == sg], list(background)).mean() > 0.5))
                    for oid, pu, re, merged, unl in score_frame(pred, gt, objects, background, args.min_px):
                        shape = str(objects[oid].get("category", objects[oid].get("shape", "?"))).split(",")[0]
                        for key in (shape, "all"):
                            s = per_shape[key]
                            s["n"] += 1
                            s["ok"] += int(pu >= 0.8 and re >= 0.8 and not merged)
                            s["merged"] += int(merged)
                            s["purity"].append(pu)
                            s["recall"].append(re)
                            s["unlabelled"].append(unl)
        summary = {k: {"n": v["n"], "ok": v["ok"], "merged": v["merged"],
                       "median_purity": float(np.median(v["purity"])), "median_recall": float(np.median(v["recall"])),
                       "mean_unlabelled": float(np.mean(v["unlabelled"]))} for k, v in per_shape.items()}
        results.append({"settings": over or "shipped", "per_shape": summary, "seconds": round(time.time() - t0, 1),
                        "background_segments_per_frame": float(np.mean(bg_segments))})
        print(f"[bench_masks] {over or 'shipped'}: all ok {summary['all']['ok']}/{summary['all']['n']} "
              f"({time.time() - t0:.0f} s)", flush=True)
    dev, date, cmd = stamp(argv, False)
    shapes = sorted({k for r in results for k in r["per_shape"]} - {"all"}) + ["all"]
    lines = [f"Masks vs ground truth, {args.suite} split {args.split}, every {args.every}th training frame; {date}; "
             f"`{cmd}`", "", "| settings | " + " | ".join(shapes) + " | background segments / frame |",
             "|---|" + "---|" * (len(shapes) + 1)]
    for r in results:
        cells = []
        for k in shapes:
            s = r["per_shape"].get(k)
            cells.append("-" if s is None else f"{s['ok']}/{s['n']} ok, {s['merged']} merged, "
                         f"P {s['median_purity']:.2f} R {s['median_recall']:.2f}")
        lines.append(f"| {r['settings']} | " + " | ".join(cells) + f" | {r['background_segments_per_frame']:.1f} |")
    publish("\n".join(lines), args.report, "masks.md", "masks.json", {"date": date, "command": cmd, "results": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
