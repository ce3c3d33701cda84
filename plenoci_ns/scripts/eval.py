"""ns-plenoci-eval: score ns-plenoci-diff change masks against scene-pair ground truth (one or several scenes)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, List, Literal, Mapping, Optional, Sequence

import tyro
from rich.console import Console
from rich.table import Table

from plenoci_ns.scripts._cli import run

from plenoci_ns.eval.diagnose import diagnose
from plenoci_ns.eval.figures import write_report
from plenoci_ns.eval.metrics import CONVENTIONS, HEADLINE_CONVENTION, THRESHOLD, EvalError, evaluate


@dataclass
class EvalConfig:
    """Score change masks written by `ns-plenoci-diff --output DIR` against ground truth `<pair>/after/change`.

    Per image: GT 1/2 -> changed, 255 -> ignored; prediction masks/binary > 127 -> changed, resized to the GT size
    (nearest). IoU/F1/precision/recall of the changed class per image, averaged over the evaluation views
    (test_filenames of after/transforms.json, else the GT files); missing predictions count as empty masks. The
    headline scores images with empty GT and empty prediction as 0 (MV3DCD/OSCD); the other conventions (1, excluded)
    and a pooled 3DGS-CD-style variant (not comparable) are reported too. Geometric-vs-appearance classification
    (balanced accuracy, per-class precision/recall) uses masks/classes. A pair without change/ (or with all-zero masks)
    is scored by false positive rate. Several scenes are averaged with equal weight.
    """

    pred: List[Path] = field(default_factory=list)
    """Output folder(s) of ns-plenoci-diff (masks/binary/<stem>.png, masks/classes/, report.json). With several,
    give as many --gt in the same order."""
    gt: List[Path] = field(default_factory=list)
    """Ground-truth folder(s) <pair>/after/change (<pair> or <pair>/after also accepted). A no-change pair may lack
    change/: then <pair>/after/transforms.json gives the evaluation views."""
    pairs: List[str] = field(default_factory=list)
    """More scenes as PRED:GT (e.g. --pairs out/a:pairs/a/after/change out/b:pairs/b/after/change)."""
    pairs_file: Optional[Path] = None
    """Text file listing scenes, one per line: 'PRED GT' or 'PRED:GT'; blank lines and '#' comments skipped."""
    out: Optional[Path] = None
    """JSON report to write. Default: <pred>/eval.json for one scene; for several, nothing unless given."""
    threshold: int = THRESHOLD
    """Prediction masks are binarised as value > threshold (field.md protocol: 127)."""
    resize: bool = False
    """Also score predictions whose aspect ratio differs from the ground truth's (e.g. transposed), stretching them to
    the GT size with a warning. Without it they are refused (same aspect ratio, other size: always resized)."""
    resize_mode: Literal["centre", "floor"] = "centre"
    """Nearest-neighbour convention for resizing predictions to the GT size: centre (source pixel containing the
    target pixel's centre; PIL NEAREST) or floor (OpenCV INTER_NEAREST). Identical for integer upscaling."""
    per_image: bool = False
    """Also print the per-image table."""
    figures: bool = True
    """Write <out>.md with, per scene, a montage (after | prediction | ground truth), per-view IoU and the class
    confusion (<out>_figures/); needs an --out (default for one scene: <pred>/eval.json)."""
    diagnose: bool = False
    """Also write stage diagnostics per scene (plenoci method outputs; loads the two checkpoints report.json names):
    where each miss and false alarm comes from -- edge rays on the ground-truth changes, evidence and gates per
    instance, instances against the ground-truth instance maps, rendered masks -- as diagnosis.md / .json and PNGs
    (plenoci_ns/eval/diagnose.py)."""
    diagnose_dir: Optional[Path] = None
    """Where --diagnose writes: default <pred>/diagnosis for each scene; with several scenes, <dir>/<scene name>."""
    overwrite_diagnosis: bool = False
    """Replace existing diagnosis folders."""


def _split_pair(s: str, where: str) -> tuple[Path, Path]:
    parts = s.split(":")
    if len(parts) != 2 or not all(parts):
        raise EvalError(f"{where}: {s!r} is not PRED:GT (exactly one ':'); for paths containing ':' use "
                        "--pred/--gt or a --pairs-file with 'PRED GT' lines")
    return Path(parts[0]), Path(parts[1])


def collect_pairs(cfg: EvalConfig) -> list[tuple[Path, Path]]:
    """All (pred, gt) scenes named by --pred/--gt, --pairs and --pairs-file, in that order."""
    if len(cfg.pred) != len(cfg.gt):
        raise EvalError(f"--pred names {len(cfg.pred)} folder(s) but --gt {len(cfg.gt)}; give one --gt per --pred "
                        "(same order), or use --pairs PRED:GT")
    pairs = list(zip(cfg.pred, cfg.gt))
    pairs += [_split_pair(s, "--pairs") for s in cfg.pairs]
    if cfg.pairs_file is not None:
        if not cfg.pairs_file.is_file():
            raise EvalError(f"--pairs-file {cfg.pairs_file} not found")
        for i, line in enumerate(cfg.pairs_file.read_text().splitlines(), 1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            toks = line.split()
            if len(toks) == 2:
                pairs.append((Path(toks[0]), Path(toks[1])))
            elif len(toks) == 1:
                pairs.append(_split_pair(toks[0], f"{cfg.pairs_file}:{i}"))
            else:
                raise EvalError(f"{cfg.pairs_file}:{i}: expected 'PRED GT' or 'PRED:GT', got {line!r}")
    if not pairs:
        raise EvalError("nothing to evaluate: give --pred <ns-plenoci-diff output> --gt <pair>/after/change, "
                        "or --pairs PRED:GT ..., or --pairs-file FILE")
    return pairs


def _f(v: Any, pct: bool = False) -> str:
    if v is None:
        return "-"
    return f"{v:.4f}%" if pct else f"{v:.3f}"


def _short(v: Any, n: int = 100) -> str:
    """A report.json value for one line: a dict's 'name' (or before/after 'source'), else compact JSON."""
    if isinstance(v, dict):
        if "name" in v:
            return str(v["name"])
        if set(v) >= {"before", "after"} and all(isinstance(v[k], dict) or v[k] is None for k in ("before", "after")):
            return "before " + str((v["before"] or {}).get("source")) + ", after " + str((v["after"] or {}).get("source"))
        v = json.dumps(v, default=str)
    v = str(v)
    return v if len(v) <= n else v[: n - 3] + "..."


def _res(r: Any) -> str:
    if isinstance(r, (list, tuple)) and len(r) == 2 and all(isinstance(x, int) for x in r):
        return f"{r[0]}x{r[1]}"
    return str(r)


def format_tables(result: Mapping[str, Any], per_image: bool = False) -> list[Any]:
    """rich Tables (binary detection, classification, false positive rate, optional per-image) for printing."""
    scenes: Sequence[Mapping[str, Any]] = result["scenes"]
    agg = result.get("aggregate")
    tables = []
    change = [s for s in scenes if s["kind"] == "change"]
    if change:
        t = Table(title="Binary change detection: per-image mean; headline scores empty GT + empty prediction as 0 "
                        "(MV3DCD/OSCD)")
        for c in ("scene", "imgs", "missing", "empty/empty", "mIoU", "F1", "P", "R", "masks at"):
            t.add_column(c, justify="left" if c == "scene" else "right")
        v = Table(title="Binary variants: empty/empty scored 1, or excluded; pooled* (3DGS-CD style)")
        for c in ("scene", "mIoU (e/e=1)", "F1 (e/e=1)", "mIoU (excl.)", "F1 (excl.)", "pooled IoU*", "pooled F1*"):
            v.add_column(c, justify="left" if c == "scene" else "right")
        for s in change:
            b = s["binary"]
            h, one, exc, po = b["headline"], b["conventions"]["one"], b["conventions"]["excluded"], b["pooled"]
            t.add_row(s["name"], str(s["num_images"]), str(len(s["missing_predictions"])), str(len(s["empty_vs_empty"])),
                      _f(h["mIoU"]), _f(h["F1"]), _f(h["precision"]), _f(h["recall"]),
                      _res(s["resolution"]["masks_produced_at"]))
            v.add_row(s["name"], _f(one["iou"]), _f(one["f1"]), _f(exc["iou"]), _f(exc["f1"]), _f(po["iou"]), _f(po["f1"]))
        if agg and "binary" in agg:
            b = agg["binary"]
            h, one, exc, po = b["headline"], b["conventions"]["one"], b["conventions"]["excluded"], b["pooled_scene_mean"]
            t.add_row(f"mean ({len(change)})", "", "", "", _f(h["mIoU"]), _f(h["F1"]), _f(h["precision"]),
                      _f(h["recall"]), "", style="bold")
            v.add_row(f"mean ({len(change)})", _f(one["iou"]), _f(one["f1"]), _f(exc["iou"]), _f(exc["f1"]),
                      _f(po["iou"]), _f(po["f1"]), style="bold")
        v.caption = "* one confusion matrix over all images of a scene: not comparable with the per-image numbers"
        tables += [t, v]
        t = Table(title="Change classification (pixels changed in GT and prediction, pooled per scene)")
        for c in ("scene", "balanced acc.", "geo P", "geo R", "app P", "app R", "classified px", "coverage"):
            t.add_column(c, justify="left" if c == "scene" else "right")
        for s in change:
            c = s["classification"]
            if not c or not c.get("available"):
                t.add_row(s["name"], "-", "-", "-", "-", "-", "-", c.get("reason", "-") if c else "-")
                continue
            t.add_row(s["name"], _f(c["balanced_accuracy"]), _f(c["geo_precision"]), _f(c["geo_recall"]),
                      _f(c["app_precision"]), _f(c["app_recall"]), str(c["num_pixels"]), _f(c["coverage"]))
        if agg and "classification" in agg:
            c = agg["classification"]
            t.add_row("mean", _f(c["balanced_accuracy"]), _f(c["geo_precision"]), _f(c["geo_recall"]),
                      _f(c["app_precision"]), _f(c["app_recall"]), "", "", style="bold")
        tables.append(t)
    nochange = [s for s in scenes if s["kind"] == "no-change"]
    if nochange:
        t = Table(title="False positive rate on no-change pairs (% of scored pixels predicted changed)")
        for c in ("scene", "imgs", "missing", "binary", "geo", "app", "resolution"):
            t.add_column(c, justify="left" if c == "scene" else "right")
        for s in nochange:
            f = s["false_positive_rate"]
            t.add_row(s["name"], str(s["num_images"]), str(len(s["missing_predictions"])), _f(f["binary_pct"], True),
                      _f(f["geo_pct"], True), _f(f["app_pct"], True), _res(s["resolution"]["masks_produced_at"]))
        if agg and "false_positive_rate" in agg:
            f = agg["false_positive_rate"]
            t.add_row("mean", "", "", _f(f["binary_pct"], True), _f(f["geo_pct"], True), _f(f["app_pct"], True), "",
                      style="bold")
        tables.append(t)
    if per_image:
        for s in scenes:
            t = Table(title=f"{s['name']}: per image (headline convention)")
            for c in ("stem", "missing", "scored px", "GT px", "pred px", "IoU", "F1", "P", "R"):
                t.add_column(c, justify="left" if c == "stem" else "right")
            for r in s["images"]:
                t.add_row(r["stem"], "yes" if r["missing_prediction"] else "", str(r["scored_px"]), str(r["gt_changed_px"]),
                          str(r["pred_changed_px"]), _f(r.get("iou")), _f(r.get("f1")), _f(r.get("precision")),
                          _f(r.get("recall")))
            tables.append(t)
    return tables


def main(cfg: EvalConfig) -> dict:
    con = Console()
    err = Console(stderr=True)
    try:
        pairs = collect_pairs(cfg)
        if cfg.diagnose:
            _check_diagnosis_dirs(cfg, pairs)  # before the scoring: a refused diagnosis must not come after it
        result = evaluate(pairs, threshold=cfg.threshold, resize=cfg.resize_mode, allow_aspect_change=cfg.resize)
    except (EvalError, FileExistsError) as e:
        err.print(f"[red]error:[/red] {e}", markup=True, highlight=False, soft_wrap=True)
        raise SystemExit(1) from e
    for t in format_tables(result, cfg.per_image):
        con.print(t)
    for s in result["scenes"]:
        meta = {k: s.get(k) for k in ("method", "thresholds_source", "feature_backend", "mask_source")}
        parts = [f"{s['kind']} pair, {s['num_images']} views ({s['stems_source']})",
                 f"masks at {_res(s['resolution']['masks_produced_at'])} ({s['resolution']['source']})"]
        parts += [f"{k}={_short(v)}" for k, v in meta.items() if v is not None]
        con.print(f"[bold]{s['name']}[/bold]: " + "; ".join(parts), highlight=False)
        for w in s["warnings"]:
            con.print(f"  [yellow]warning:[/yellow] {w}", highlight=False)
    con.print(f"Headline convention '{HEADLINE_CONVENTION}' (of {', '.join(CONVENTIONS)}): "
              "images with empty GT and empty prediction score 0, as MV3DCD/OSCD do, for comparability with the "
              "published tables.", highlight=False)
    out = _report_path(cfg, pairs)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2) + "\n")
        con.print(f"wrote {out}", highlight=False)
        if cfg.figures:
            rep = write_report(result, out)
            con.print(f"wrote {rep['markdown']} (montage, per-view IoU, class confusion in "
                      f"{out.with_name(out.stem + '_figures')}/)", highlight=False)
    else:
        con.print("(pass --out FILE.json to save the report)", highlight=False)
    if cfg.diagnose:
        _run_diagnose(cfg, pairs, result, err)
    return result


def _report_path(cfg: EvalConfig, pairs) -> Optional[Path]:
    return cfg.out if cfg.out is not None else (Path(pairs[0][0]) / "eval.json" if len(pairs) == 1 else None)


def _diagnosis_dir(cfg: EvalConfig, pairs, pred, name: Optional[str] = None) -> Optional[Path]:
    """Where --diagnose writes scene ``pred``: <pred>/diagnosis, --diagnose-dir for one scene, else
    --diagnose-dir/<scene name> (None while the name, known after scoring, is not given)."""
    if cfg.diagnose_dir is None:
        return Path(pred) / "diagnosis"
    if len(pairs) == 1:
        return cfg.diagnose_dir
    return None if name is None else cfg.diagnose_dir / name.replace("/", "_")


def _check_diagnosis_dirs(cfg: EvalConfig, pairs) -> None:
    """Refuse --diagnose before any scoring when its folder exists (without --overwrite-diagnosis) or would hold
    the --out report (which the diagnosis' atomic write would then refuse, or replace)."""
    dirs = [d for d in (_diagnosis_dir(cfg, pairs, p) for p, _ in pairs) if d is not None]
    for d in dirs:
        if d.exists() and not cfg.overwrite_diagnosis:
            raise EvalError(f"--diagnose: {d} exists: pass --overwrite-diagnosis to replace it, or --diagnose-dir "
                            "another folder (nothing was scored or written)")
    out = _report_path(cfg, pairs)
    for d in dirs + ([cfg.diagnose_dir] if cfg.diagnose_dir is not None else []):
        if out is not None and out.resolve().is_relative_to(d.resolve()):
            raise EvalError(f"--out {out} lies inside the diagnosis folder {d}: give --out and --diagnose-dir "
                            "different folders (nothing was scored or written)")


def _run_diagnose(cfg: EvalConfig, pairs, result, err) -> None:
    for (pred, gt), s in zip(pairs, result["scenes"]):
        d = _diagnosis_dir(cfg, pairs, pred, s["name"])
        try:
            diagnose(Path(pred), Path(gt), d, overwrite=cfg.overwrite_diagnosis)
        except (EvalError, FileExistsError) as e:
            err.print(f"[red]error:[/red] --diagnose {pred}: {e}", markup=True, highlight=False, soft_wrap=True)
            raise SystemExit(1) from e


def entrypoint() -> None:
    run("ns-plenoci-eval", main, tyro.cli(EvalConfig))


if __name__ == "__main__":
    entrypoint()
