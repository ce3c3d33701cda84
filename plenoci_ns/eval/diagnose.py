"""Stage diagnostics of one scored pair (``ns-plenoci-eval --diagnose``): where each miss and false alarm comes from.

Input: an ``ns-plenoci-diff`` output folder (``report.json``, ``masks/``, ``evidence.pt``) and the pair's ground truth
(``<pair>/after/change``; the captures' ``instance_path`` maps when they have them). The two models are loaded from
the checkpoints ``report.json`` names. The chain of the paper's pipeline (sec. 4.1-4.2) is followed stage by stage,
at the evaluation views (where ground truth exists) and, from ``evidence.pt``, at the sample views:

1. **Edge rays** at each evaluation view, selected exactly as the diff selects them at its sample views
   (``evidence.collect_rays``): how many ground-truth changed pixels are edge rays, per ground-truth object how many
   rays land on it and their mean delta (eq. 10) -- a changed object that no edge ray reaches cannot become an anchor.
2. **Evidence per primitive**, per instance: anchors, mean anchor delta (score), occupancy psi, geometric score /
   mass / mean w_geo, and which gate each instance fails (``InstanceDecision.failed_gates``).
3. **Instance segmentation** against the ground-truth instance maps: at the pixels of the evaluation views (which
   predicted instance renders dominant on each ground-truth object: pixel purity and recall), and per Gaussian through
   ``plenoci_ns.eval.instances`` (purity / recall of each object's Gaussians, share of the largest instance) when that
   module is present.
4. **Per-instance scores against the truth**: each instance's share of ground-truth changed pixels among the pixels
   it dominates, and whether the gating got it right (TP / FP / FN / TN at the instance level).
5. **Rendered masks**: each missed ground-truth pixel gets a cause -- nothing rendered there; a changed instance
   renders there but below tau_mask; or the dominant instance was not marked, with the gates it failed -- and each
   false-alarm pixel is charged to the changed instance with the largest rendered weight there.

Everything is counted at the ground-truth resolution (render-size arrays resized by nearest neighbour, as the scoring
protocol does), so hits + misses = ground-truth changed pixels and hits / misses / false alarms equal the
``tp / fn / fp`` of ``evaluate_scene``. Writes ``diagnosis.md``, ``diagnosis.json``, ``views/<stem>.png`` (render, GT,
prediction, outcome by cause, edge rays by delta, predicted and ground-truth instances) and
``sample_views/<name>.png`` (the saved edge and PlenoCI rays of the first sample views).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch

from ..change.changes import ModelGeometry
from ..change.detect import mutual_test
from ..change.evidence import collect_rays, load_evidence, render_pair
from ..change.features import FeatureConfig, FeatureExtractor
from ..change.gating import gate_model, thresholds_of_report
from ..change.grid import instance_coverage
from ..change.run import DiffInputError, _run_ref, eval_and_sample_cameras, load_model
from ..data.scene_pair import AtomicOutputDir, read_change_mask
from ..plenoptic import default_config
from ..render import render
from .instances import background_ids_of_pair, gaussian_gt_labels, instance_report, load_instance_views, trainer_views
from .metrics import (APPEARANCE, GEOMETRIC, IGNORE, EvalError, _resolve_gt, read_binary_prediction,
                      read_class_prediction, resize_nearest)

MISS_COLOURS = {  # BGR for OpenCV
    "hit": (60, 200, 60),
    "false alarm": (200, 40, 200),
    "nothing rendered": (90, 90, 90),
    "changed instance below tau_mask": (0, 215, 255),
    "no anchors": (40, 40, 230),
    "score < tau_inst": (0, 128, 255),
    "psi < tau_anc": (255, 160, 0),
    "score < tau_inst, psi < tau_anc": (180, 105, 255),
    "phi < tau_phi": (0, 80, 160),
    "shading < tau_shade": (160, 160, 0),
    "colour < tau_colour": (120, 200, 200),
    "dropped as a fragment (grouping)": (255, 255, 255),
}
MIN_COVER = 0.05
"""Rendered weight below which a pixel counts as showing no instance."""


class DiagnoseError(EvalError):
    """Bad input to --diagnose; the message names the file and the fix."""


@dataclass
class DiagnoseInputs:
    pred: Path
    gt: Path
    report: Dict[str, Any]
    models: Tuple[Any, Any]  # run.LoadedModel
    eval_cams: Dict[str, Any]
    sample_cams: List[Any]
    sample_names: List[str]
    saved: Any  # evidence.SavedEvidence
    thresholds: Any  # gating.Thresholds
    stems: List[str]
    gt_masks: Dict[str, np.ndarray]
    gt_instances: Dict[str, Optional[np.ndarray]]
    object_names: Dict[int, str]
    pair_dir: Optional[Path]
    device: torch.device
    backend: str = "auto"
    warnings: List[str] = field(default_factory=list)


def _instance_maps(capture: Path) -> Dict[str, Path]:
    """stem -> instance map path of a capture (frames[].instance_path), {} when it has none."""
    tf = capture / "transforms.json"
    if not tf.is_file():
        return {}
    meta = json.loads(tf.read_text())
    return {Path(fr["file_path"]).stem: capture / fr["instance_path"] for fr in meta.get("frames", [])
            if fr.get("instance_path")}


def _read_ids(path: Path) -> np.ndarray:
    a = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if a is None:
        raise DiagnoseError(f"{path}: cannot read the instance map")
    return a.astype(np.int64) if a.ndim == 2 else a[..., 0].astype(np.int64)


def load_inputs(pred: Path, gt: Path, device: str = "auto") -> DiagnoseInputs:
    """Read everything the diagnosis needs and check it belongs together (fails before any rendering)."""
    pred, gt = Path(pred), Path(gt)
    rp = pred / "report.json"
    if not rp.is_file():
        raise DiagnoseError(f"{rp} not found: --pred must be an ns-plenoci-diff output folder")
    report = json.loads(rp.read_text())
    if report.get("method") != "plenoci":
        raise DiagnoseError(f"{rp}: method {report.get('method')!r}; --diagnose follows the PlenoCI pipeline's stages "
                            "and needs an ns-plenoci-diff --method plenoci output")
    ev_path = pred / "evidence.pt"
    if not ev_path.is_file():
        raise DiagnoseError(f"{ev_path} not found: it is written by ns-plenoci-diff since 2026-12-15; re-run the diff "
                            "(same checkpoints and settings) to get it")
    try:
        saved = load_evidence(ev_path)
        models = (load_model(_run_ref(Path(report["before"]), "before")), load_model(_run_ref(Path(report["after"]), "after")))
    except (DiffInputError, ValueError, FileNotFoundError) as e:
        raise DiagnoseError(f"{pred}: {e}") from e
    for t, m in enumerate(models):
        if len(m.gaussians) != saved.n_gaussians[t]:
            raise DiagnoseError(f"{m.ckpt_path} has {len(m.gaussians)} Gaussians but {ev_path} was written for "
                                f"{saved.n_gaussians[t]}: the checkpoint changed since the diff; re-run the diff")
    views = eval_and_sample_cameras(models[1], len(saved.sample_views))
    eval_cams, sample_cams, sample_names = views.eval_cams, views.sample_cams, views.sample_names
    warnings = []
    if sample_names != saved.sample_views:
        warnings.append(f"sample views chosen now {sample_names[:4]}... differ from the diff's "
                        f"{saved.sample_views[:4]}...; sample-view pictures use the diff's order where names match")
    th = thresholds_of_report(report["thresholds"])  # an older diff's report lacks the later switches: off
    src = _resolve_gt(gt)
    gt_masks = {s: (read_change_mask(p) if p is not None else np.zeros(src.size_of[s], np.uint8))
                for s, p in src.paths.items()}
    after_dir = src.change_dir.parent
    pair_dir = after_dir.parent if after_dir.name == "after" else None
    inst_paths = _instance_maps(after_dir)
    gt_inst = {s: (_read_ids(inst_paths[s]) if s in inst_paths else None) for s in src.stems}
    if not inst_paths:
        warnings.append(f"{after_dir / 'transforms.json'}: no instance_path maps; the per-object tables are empty")
    names: Dict[int, str] = {}
    if pair_dir is not None and (pair_dir / "pair.json").is_file():
        info = json.loads((pair_dir / "pair.json").read_text())
        for k, v in (info.get("instances") or {}).items():
            try:
                names[int(k)] = str(v)
            except ValueError:
                pass
        for c in info.get("changes") or []:
            if isinstance(c, dict) and c.get("instance_id") is not None:
                i = int(c["instance_id"])
                tag = f"{c.get('kind')}/{c.get('op')}"
                names[i] = f"{names.get(i, c.get('object', i))} [{tag}]"
    missing = [s for s in src.stems if s not in eval_cams]
    if missing:
        raise DiagnoseError(f"evaluation views {missing[:5]} of {src.change_dir} are not test views of the after "
                            f"model's capture ({models[1].config_path})")
    dev = torch.device("cuda" if (device == "auto" and torch.cuda.is_available()) else
                       ("cpu" if device == "auto" else device))
    return DiagnoseInputs(pred, gt, report, models, eval_cams, sample_cams, sample_names, saved, th, list(src.stems),
                          gt_masks, gt_inst, names, pair_dir, dev, warnings)


def _extractor(report: Dict[str, Any], device: torch.device):
    fb = report.get("feature_backend") or {}
    backend = "fallback" if str(fb.get("name", "")).startswith("fallback") else (fb.get("backend") or "auto")
    kw = {k: fb[k] for k in ("long_side", "patch_size") if fb.get(k) is not None}
    return FeatureExtractor(FeatureConfig(backend=backend, device=str(device), **kw))


def _gate(inp: DiagnoseInputs):
    """Per-primitive evidence pooled as the diff pooled it, and every instance's decision."""
    ev = inp.saved.pool()
    geometry = ModelGeometry.of(*(m.gaussians for m in inp.models), {})  # the diff's gap and partner colours
    gated = []
    for t in (0, 1):
        ids = inp.saved.instance_ids[t]
        gated.append(gate_model(ev.models[t], ids, inp.saved.opacity[t], inp.thresholds, t, all_instances=True,
                                gap=geometry.gap[t], shade_rgb=geometry.shade(t)))
    marks = [[c for c, _, _ in gated], [g for _, g, _ in gated]]
    if inp.thresholds.tau_mutual > 0:  # the mutual test reads both models' marks (detect.decide)
        marks = mutual_test([d for _, _, dec in gated for d in dec], marks[0], marks[1], inp.saved.instance_ids,
                            inp.saved.opacity, inp.thresholds, geometry.partner_index)
    return ev, [(marks[0][t], marks[1][t], {d.instance: d for d in gated[t][2]}) for t in (0, 1)]


def _decision_row(d, th) -> Dict[str, Any]:
    r = dataclasses.asdict(d)
    r["failed_gates"] = d.failed_gates(th)
    r["failed_geo_gates"] = d.failed_geo_gates(th) if d.changed else []
    return r


def _cause(d, th) -> str:
    g = d.failed_gates(th)
    if "no anchors" in g:
        return "no anchors"
    return ", ".join(g) if g else "changed instance below tau_mask"


def view_diagnosis(inp: DiagnoseInputs, g0, g1, stem: str, gating, extractor) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """Numbers and picture layers of one evaluation view (module docstring, stages 1, 3-5). ``gating[t]`` is
    (marked [N] bool, geometric [N] bool, {instance: InstanceDecision})."""
    cam = inp.eval_cams[stem].to(device=inp.device)
    gtm = inp.gt_masks[stem]
    H, W = gtm.shape
    ecfg = dataclasses.replace(inp.saved.evidence_config, use_plenoci=False)
    pcfg = dataclasses.replace(default_config(), backend=inp.backend)
    p = render_pair(g0, g1, cam, ecfg, pcfg)
    feats = [extractor.dense(q["rgb"]) for q in p]
    tab = collect_rays(g0, g1, cam, p, feats, extractor, ecfg, pcfg)
    er = tab.edge_rays()
    delta = tab.delta(ecfg.w_rgb, ecfg.w_feat, ecfg.rgb_error)[er].numpy()
    h, w = cam.height, cam.width
    ray_img = np.zeros((h, w), bool)
    ray_delta = np.full((h, w), np.nan, np.float64)
    py, px = tab.pix[er, 0].numpy(), tab.pix[er, 1].numpy()
    ray_img[py, px] = True
    ray_delta[py, px] = delta

    def to_gt(a):
        return a if a.shape[:2] == (H, W) else resize_nearest(a, (H, W))

    # predicted masks as scored (files), at the GT size
    bfile, cfile = inp.pred / "masks" / "binary" / f"{stem}.png", inp.pred / "masks" / "classes" / f"{stem}.png"
    pb = resize_nearest(read_binary_prediction(bfile), (H, W)) if bfile.is_file() else np.zeros((H, W), bool)
    pc = resize_nearest(read_class_prediction(cfile), (H, W)) if cfile.is_file() else pb.astype(np.uint8)
    # per-instance rendered weight of both models -> dominant instance, changed soft mask
    cov = [instance_coverage(g, {stem: cam}, inp.backend)[stem].float().cpu() for g in (g0, g1)]
    n_inst = [c.shape[-1] for c in cov]
    allc = torch.cat(cov, -1)
    vmax, arg = allc.max(-1)
    dom_model = (arg >= n_inst[0]).long()
    dom_inst = torch.where(dom_model == 1, arg - n_inst[0], arg)
    ch_vec = []
    for t, g in enumerate((g0, g1)):
        ids = g.instance_ids.cpu().long()
        sel = (ids >= 0) & gating[t][0].cpu()
        v = torch.zeros(n_inst[t])
        v[ids[sel].unique()] = 1.0  # an instance is marked when the diff marked its Gaussians
        ch_vec.append(v)
    soft_t = [cov[t] * ch_vec[t] for t in (0, 1)]  # [h,w,n] weight of changed instances
    soft = torch.maximum(soft_t[0].sum(-1), soft_t[1].sum(-1))
    ch_best = torch.cat(soft_t, -1).max(-1)
    fa_model = (ch_best.indices >= n_inst[0]).long()
    fa_inst = torch.where(fa_model == 1, ch_best.indices - n_inst[0], ch_best.indices)
    rerender = (soft >= inp.thresholds.tau_mask).numpy()

    vmax_g, dm_g, di_g = to_gt(vmax.numpy()), to_gt(dom_model.numpy()), to_gt(dom_inst.numpy())
    soft_g, fam_g, fai_g = to_gt(soft.numpy()), to_gt(fa_model.numpy()), to_gt(fa_inst.numpy())
    ray_g, rayd_g = to_gt(ray_img), to_gt(ray_delta)
    scored = gtm != IGNORE
    gch = (gtm == GEOMETRIC) | (gtm == APPEARANCE)
    hit = gch & pb
    miss = gch & ~pb
    fa = pb & ~gch & scored
    # miss causes
    cause_img = np.empty((H, W), object)
    causes: Counter = Counter()
    miss_by_inst: Counter = Counter()
    for y, x in zip(*np.nonzero(miss)):
        if soft_g[y, x] > MIN_COVER:
            c = "changed instance below tau_mask"
        elif vmax_g[y, x] < MIN_COVER:
            c = "nothing rendered"
        else:
            t, m = int(dm_g[y, x]), int(di_g[y, x])
            d = gating[t][2].get(m)
            c = "no anchors" if d is None else ("dropped as a fragment (grouping)" if d.changed else
                                                _cause(d, inp.thresholds))
            miss_by_inst[(t, m)] += 1
        causes[c] += 1
        cause_img[y, x] = c
    fa_by_inst: Counter = Counter()
    unattributed = 0
    for y, x in zip(*np.nonzero(fa)):
        if soft_g[y, x] > 0:
            fa_by_inst[(int(fam_g[y, x]), int(fai_g[y, x]))] += 1
        else:
            unattributed += 1
    # per ground-truth object (pixel level)
    objects = []
    gi = inp.gt_instances.get(stem)
    if gi is not None:
        gi = gi if gi.shape == (H, W) else resize_nearest(gi, (H, W))
        for o in np.unique(gi):
            sel = (gi == o) & scored
            if not sel.any():
                continue
            shown = sel & (vmax_g >= MIN_COVER)
            pairs = Counter(zip(dm_g[shown].tolist(), di_g[shown].tolist()))
            top = pairs.most_common(1)[0] if pairs else None
            top_purity = None
            if top is not None:
                dom_sel = (dm_g == top[0][0]) & (di_g == top[0][1]) & (vmax_g >= MIN_COVER) & scored
                top_purity = float((dom_sel & (gi == o)).sum() / max(1, dom_sel.sum()))
            rays = sel & ray_g
            objects.append({
                "object": int(o), "name": inp.object_names.get(int(o)), "px": int(sel.sum()),
                "gt_changed_px": int((sel & gch).sum()), "gt_geometric_px": int((sel & (gtm == GEOMETRIC)).sum()),
                "gt_appearance_px": int((sel & (gtm == APPEARANCE)).sum()),
                "hit_px": int((sel & hit).sum()), "miss_px": int((sel & miss).sum()),
                "false_alarm_px": int((sel & fa).sum()),
                "edge_rays": int(rays.sum()), "edge_ray_mean_delta": float(np.nanmean(rayd_g[rays])) if rays.any() else None,
                "dominant_instance": None if top is None else {"model": ("before", "after")[top[0][0]],
                                                                "instance": int(top[0][1])},
                "pixel_recall": None if top is None else float(top[1] / sel.sum()),
                "pixel_purity": top_purity,
            })
    inst_px: Dict[Tuple[int, int], Dict[str, int]] = defaultdict(lambda: {"px": 0, "gt_changed_px": 0})
    shown = (vmax_g >= MIN_COVER) & scored
    for t, m, c in zip(dm_g[shown].tolist(), di_g[shown].tolist(), gch[shown].tolist()):
        inst_px[(t, m)]["px"] += 1
        inst_px[(t, m)]["gt_changed_px"] += int(c)
    n_gt = int(gch.sum())
    row = {
        "stem": stem, "size": [W, H], "render_size": [w, h], "gt_changed_px": n_gt, "hit_px": int(hit.sum()),
        "miss_px": int(miss.sum()), "false_alarm_px": int(fa.sum()), "scored_px": int(scored.sum()),
        "edge_rays": int(er.numel()), "gt_changed_px_on_edge_rays": int((gch & ray_g).sum()),
        "edge_ray_coverage_of_gt": (float((gch & ray_g).sum()) / n_gt) if n_gt else None,
        "edge_ray_mean_delta_on_gt_changed": float(np.nanmean(rayd_g[gch & ray_g])) if (gch & ray_g).any() else None,
        "edge_ray_mean_delta_elsewhere": float(np.nanmean(rayd_g[~gch & scored & ray_g]))
        if (~gch & scored & ray_g).any() else None,
        "miss_causes": dict(causes),
        "misses_by_unmarked_instance": [{"model": ("before", "after")[t], "instance": m, "px": n}
                                        for (t, m), n in miss_by_inst.most_common()],
        "false_alarms_by_instance": [{"model": ("before", "after")[t], "instance": m, "px": n}
                                     for (t, m), n in fa_by_inst.most_common()],
        "false_alarm_px_unattributed": unattributed,
        "rerendered_mask_disagreement_px": int((to_gt(rerender) != pb).sum()),
        "objects": objects,
    }
    layers = {"rgb": p[1]["rgb"].clamp(0, 1).cpu().numpy(), "gt": gtm, "pred_classes": pc, "hit": hit, "miss": miss,
              "fa": fa, "cause": cause_img, "ray_delta": rayd_g, "dom_model": dm_g, "dom_inst": di_g, "vmax": vmax_g,
              "gt_instances": gi}
    return row, {"layers": layers, "inst_px": dict(inst_px)}


# ---------------------------------------------------------------------------------------------------------------
# Gaussian-level instance quality (plenoci_ns.eval.instances, the lead's module on main)
# ---------------------------------------------------------------------------------------------------------------


def _train_views(m) -> Tuple[Path, Dict[str, Any]]:
    """(capture folder, stem -> camera in the model's frame) of a loaded run's training views."""
    return trainer_views(m.trainer_config, "train")


def gaussian_instance_quality(inp: DiagnoseInputs, gaussians: Sequence[Any]) -> Dict[str, Any]:
    """Per model: per ground-truth object, purity / recall of its Gaussians and the largest instance's share, with
    ``plenoci_ns.eval.instances`` (per-Gaussian labels voted from the model's own capture's instance maps over its
    training views; background ids from pair.json). Scored on the ids the diff gated on. The labels are returned
    under ``_labels`` for the evidence table."""
    out: Dict[str, Any] = {"available": True}
    for m, g in zip(inp.models, gaussians):
        capture, cams = _train_views(m)
        try:
            views = load_instance_views(capture, cams)
        except (FileNotFoundError, ValueError) as e:
            out[m.name] = {"available": False, "reason": str(e)}
            continue
        if not views:
            out[m.name] = {"available": False, "reason": f"no instance_path maps in {capture}/transforms.json"}
            continue
        labels, _ = gaussian_gt_labels(g, views, backend=inp.backend)
        bg, names = (background_ids_of_pair(capture.parent) if (capture.parent / "pair.json").is_file() else ([0], {}))
        rep = instance_report(g.instance_ids, labels, bg, names=names)
        out[m.name] = {"available": True, "capture": str(capture), "views": f"{len(views)} train views",
                       "background_ids": list(bg), **_jsonable(rep), "_labels": labels}
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, torch.Tensor):
        return x.tolist()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating,)):
        return float(x)
    return x


def evidence_by_object(inp: DiagnoseInputs, ev, labels: Sequence[Optional[torch.Tensor]]) -> List[Dict[str, Any]]:
    """Stage 2 per ground-truth object (needs per-Gaussian labels): its Gaussians, anchors, mean anchor delta, and
    the sample-view edge rays pooled into them."""
    rows = []
    for t in (0, 1):
        lab = labels[t]
        if lab is None:
            continue
        lab = torch.as_tensor(lab).long().reshape(-1)
        me = ev.models[t]
        for o in torch.unique(lab).tolist():
            sel = lab == o
            anc = sel & (me.count > 0)
            dbar = me.delta_sum[anc] / me.count[anc]
            rows.append({"model": ("before", "after")[t], "object": int(o), "name": inp.object_names.get(int(o)),
                         "gaussians": int(sel.sum()), "anchors": int(anc.sum()),
                         "edge_rays_pooled": int(me.count[sel].sum()),
                         "mean_anchor_delta": float(dbar.mean()) if anc.any() else None,
                         "max_anchor_delta": float(dbar.max()) if anc.any() else None,
                         "plenoci_rays_pooled": int(me.plenoci_count[sel].sum()),
                         "w_geo_mass": float(me.wgeo_sum[sel].sum())})
    return rows


# ---------------------------------------------------------------------------------------------------------------
# Pictures
# ---------------------------------------------------------------------------------------------------------------


def _palette(n: int) -> np.ndarray:
    rng = np.random.default_rng(7)
    p = rng.integers(40, 255, size=(max(n, 1), 3)).astype(np.uint8)
    return p


def _tile(img: np.ndarray, title: str, scale: int) -> np.ndarray:
    big = cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    bar = np.full((18, big.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, title, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, big], 0)


def _classes_bgr(c: np.ndarray) -> np.ndarray:
    out = np.zeros(c.shape + (3,), np.uint8)
    out[c == GEOMETRIC] = (40, 40, 230)
    out[c == APPEARANCE] = (240, 110, 40)
    out[c == IGNORE] = (128, 128, 128)
    return out


def _heat(v: np.ndarray, base: np.ndarray) -> np.ndarray:
    out = (base * 0.35).astype(np.uint8)
    sel = ~np.isnan(v)
    if sel.any():
        q = np.clip(v[sel] / max(float(np.nanmax(v)), 1e-6), 0, 1)
        col = cv2.applyColorMap((q * 255).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_INFERNO).reshape(-1, 3)
        out[sel] = col
    return out


def view_picture(path: Path, row: Dict[str, Any], L: Dict[str, np.ndarray]) -> None:
    H, W = L["gt"].shape
    scale = max(1, 256 // W)
    rgb = (L["rgb"][..., ::-1] * 255).astype(np.uint8)
    if rgb.shape[:2] != (H, W):
        rgb = cv2.resize(rgb, (W, H), interpolation=cv2.INTER_NEAREST)
    outcome = (rgb * 0.3).astype(np.uint8)
    outcome[L["hit"]] = MISS_COLOURS["hit"]
    outcome[L["fa"]] = MISS_COLOURS["false alarm"]
    for y, x in zip(*np.nonzero(L["miss"])):
        outcome[y, x] = MISS_COLOURS.get(L["cause"][y, x], (255, 255, 255))
    outcome[L["gt"] == IGNORE] = (128, 128, 128)
    key = L["dom_model"] * 10_000 + L["dom_inst"]
    uniq, inv = np.unique(key, return_inverse=True)
    inst = _palette(len(uniq))[inv.reshape(key.shape)]
    inst[L["vmax"] < MIN_COVER] = 0
    tiles = [_tile(rgb, "after render", scale), _tile(_classes_bgr(L["gt"]), "GT (red geo, blue app)", scale),
             _tile(_classes_bgr(L["pred_classes"]), "prediction", scale),
             _tile(outcome, "hit / miss by cause / FA", scale),
             _tile(_heat(L["ray_delta"], rgb), "edge rays: delta", scale),
             _tile(inst, "dominant instance (both models)", scale)]
    gi = L["gt_instances"]
    if gi is not None:
        u, inv = np.unique(gi, return_inverse=True)
        tiles.append(_tile(_palette(len(u))[inv.reshape(gi.shape)], "GT instances", scale))
    while len(tiles) % 4:
        tiles.append(np.full_like(tiles[0], 255))
    rows = [np.concatenate(tiles[i:i + 4], 1) for i in range(0, len(tiles), 4)]
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.concatenate(rows, 0))


def sample_view_picture(path: Path, g1, cam, table, ecfg, tau2: float, temperature: float, backend: str = "auto") -> None:
    """After render at a sample view with the diff's saved edge rays (delta) and PlenoCI rays (w_geo)."""
    rgb = (render(g1, cam, backend=backend)["rgb"].clamp(0, 1).cpu().numpy()[..., ::-1] * 255).astype(np.uint8)
    H, W = rgb.shape[:2]
    er = table.edge_rays()
    d = np.full((H, W), np.nan)
    d[table.pix[er, 0].numpy(), table.pix[er, 1].numpy()] = table.delta(ecfg.w_rgb, ecfg.w_feat, ecfg.rgb_error)[er].numpy()
    pr, wg = table.plenoci_rays(tau2, temperature)
    wimg = np.full((H, W), np.nan)
    wimg[table.pix[pr, 0].numpy(), table.pix[pr, 1].numpy()] = wg.numpy()
    scale = max(1, 256 // W)
    img = np.concatenate([_tile(rgb, "after render (sample view)", scale),
                          _tile(_heat(d, rgb), f"edge rays: delta ({er.numel()})", scale),
                          _tile(_heat(wimg, rgb), f"PlenoCI rays: w_geo ({pr.numel()})", scale)], 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)


# ---------------------------------------------------------------------------------------------------------------
# The whole diagnosis
# ---------------------------------------------------------------------------------------------------------------


def diagnose(pred: Path, gt: Path, out: Path, device: str = "auto", overwrite: bool = False,
             n_sample_pictures: int = 4, backend: str = "auto", log=print) -> Dict[str, Any]:
    """Diagnose one scored pair into ``out`` (refused if it exists, unless ``overwrite``); returns the JSON dict.
    ``backend``: renderer of the diagnosis's own renders (see plenoci_ns.render.render)."""
    out = Path(out)
    if out.exists() and not overwrite:
        raise DiagnoseError(f"{out} exists: pass --overwrite-diagnosis to replace it (nothing was written)")
    t0 = time.time()
    inp = load_inputs(pred, gt, device)
    inp.backend = backend
    # the ids the diff gated on (instance ids, or superpoints where they had collapsed): coverage renders use them
    g0, g1 = (dataclasses.replace(m.gaussians, instance_ids=inp.saved.instance_ids[t].to(m.gaussians.means.device))
              .to(inp.device) for t, m in enumerate(inp.models))
    th = inp.thresholds
    ev, gating = _gate(inp)
    # what the diff finally marked (change_channels.pt: after grouping drops fragments) vs re-gating the evidence
    cc = torch.load(inp.pred / "change_channels.pt", map_location="cpu", weights_only=False)
    marked = [cc[k][:, 0] > 0.5 for k in ("before", "after")]
    mismatch = [int((marked[t] != gating[t][0]).sum()) for t in (0, 1)]
    if any(mismatch):
        inp.warnings.append(f"{mismatch} Gaussians (before, after) are marked differently in change_channels.pt than by "
                            "re-gating the saved evidence (the diff's grouping drops fragments below min_primitives); "
                            "masks are attributed with what the diff marked")
    gating = [(marked[t], gating[t][1], gating[t][2]) for t in (0, 1)]
    extractor = _extractor(inp.report, inp.device)
    with AtomicOutputDir(out, overwrite) as tmp:
        views, inst_px = [], defaultdict(lambda: {"px": 0, "gt_changed_px": 0})
        for stem in inp.stems:
            row, extra = view_diagnosis(inp, g0, g1, stem, gating, extractor)
            views.append(row)
            for k, v in extra["inst_px"].items():
                inst_px[k]["px"] += v["px"]
                inst_px[k]["gt_changed_px"] += v["gt_changed_px"]
            view_picture(tmp / "views" / f"{stem}.png", row, extra["layers"])
            log(f"diagnose: {stem}: GT {row['gt_changed_px']} px, hits {row['hit_px']}, misses {row['miss_px']}, "
                f"false alarms {row['false_alarm_px']}")
        ecfg = inp.saved.evidence_config
        pc = inp.saved.plenoci_config
        for k, name in enumerate(inp.saved.sample_views[:n_sample_pictures]):
            if name in inp.sample_names:
                cam = inp.sample_cams[inp.sample_names.index(name)].to(device=inp.device)
                sample_view_picture(tmp / "sample_views" / f"{name}.png", g1, cam, inp.saved.tables[k], ecfg,
                                    pc["tau2"], pc["temperature"], inp.backend)
        # per-instance table against the truth
        instances = []
        for t in (0, 1):
            for m, d in gating[t][2].items():
                px = inst_px.get((t, m), {"px": 0, "gt_changed_px": 0})
                share = px["gt_changed_px"] / px["px"] if px["px"] else None
                truth = None if share is None else share >= 0.5
                verdict = None if truth is None else {(True, True): "TP", (True, False): "FP", (False, True): "FN",
                                                      (False, False): "TN"}[(d.changed, truth)]
                r = _decision_row(d, th)
                r.update({"model": ("before", "after")[t], "eval_px": px["px"], "eval_gt_changed_px": px["gt_changed_px"],
                          "gt_changed_share": share, "truth_changed": truth, "verdict": verdict})
                instances.append(r)
        gq = gaussian_instance_quality(inp, (g0, g1))
        labels = [gq.get(n, {}).pop("_labels", None) if isinstance(gq.get(n), dict) else None
                  for n in ("before", "after")]
        by_object = evidence_by_object(inp, ev, labels)
        result = summarise(inp, views, instances, by_object, gq, ev)
        result["seconds"] = time.time() - t0
        (tmp / "diagnosis.json").write_text(json.dumps(_jsonable(result), indent=2, default=str) + "\n")
        (tmp / "diagnosis.md").write_text(markdown(result))
    log(f"diagnose: wrote {out}/diagnosis.md ({time.time() - t0:.1f} s)")
    return result


def summarise(inp: DiagnoseInputs, views, instances, by_object, gq, ev) -> Dict[str, Any]:
    tot = Counter()
    causes: Counter = Counter()
    for v in views:
        for k in ("gt_changed_px", "hit_px", "miss_px", "false_alarm_px", "scored_px", "gt_changed_px_on_edge_rays",
                  "edge_rays", "false_alarm_px_unattributed"):
            tot[k] += v[k]
        causes.update(v["miss_causes"])
    fa_inst: Counter = Counter()
    for v in views:
        for r in v["false_alarms_by_instance"]:
            fa_inst[(r["model"], r["instance"])] += r["px"]
    verdicts = Counter(r["verdict"] for r in instances if r["verdict"])
    # objects over all views
    objs: Dict[int, Dict[str, Any]] = {}
    for v in views:
        for o in v["objects"]:
            a = objs.setdefault(o["object"], {"object": o["object"], "name": o["name"], "px": 0, "gt_changed_px": 0,
                                              "hit_px": 0, "miss_px": 0, "false_alarm_px": 0, "edge_rays": 0,
                                              "_dsum": 0.0, "_rec": [], "_pur": [], "dominant": Counter()})
            for k in ("px", "gt_changed_px", "hit_px", "miss_px", "false_alarm_px", "edge_rays"):
                a[k] += o[k]
            if o["edge_ray_mean_delta"] is not None:
                a["_dsum"] += o["edge_ray_mean_delta"] * o["edge_rays"]
            if o["pixel_recall"] is not None:
                a["_rec"].append((o["pixel_recall"], o["px"]))
                a["_pur"].append((o["pixel_purity"], o["px"]))
                di = o["dominant_instance"]
                a["dominant"][f"{di['model']}:{di['instance']}"] += o["px"]
    objects = []
    for a in sorted(objs.values(), key=lambda r: r["object"]):
        wsum = sum(w for _, w in a["_rec"])
        objects.append({k: v for k, v in a.items() if not k.startswith("_") and k != "dominant"} | {
            "edge_ray_mean_delta": a["_dsum"] / a["edge_rays"] if a["edge_rays"] else None,
            "pixel_recall": sum(r * w for r, w in a["_rec"]) / wsum if wsum else None,
            "pixel_purity": sum(r * w for r, w in a["_pur"]) / wsum if wsum else None,
            "dominant_instance": a["dominant"].most_common(1)[0][0] if a["dominant"] else None})
    th = inp.thresholds
    return {
        "pred": str(inp.pred), "gt": str(inp.gt), "pair": str(inp.pair_dir) if inp.pair_dir else None,
        "thresholds": th.to_dict(), "thresholds_source": inp.report.get("thresholds_source"),
        "feature_backend": (inp.report.get("feature_backend") or {}).get("name"),
        "evidence_settings": ev.settings, "n_gaussians": list(inp.saved.n_gaussians),
        "sample_view_edge_rays": ev.n_edge_rays, "sample_view_plenoci_rays": ev.n_plenoci_rays,
        "largest_instance_share": [_largest_share(inp.saved.instance_ids[t]) for t in (0, 1)],
        "n_instances": [int(torch.unique(inp.saved.instance_ids[t][inp.saved.instance_ids[t] >= 0]).numel())
                        for t in (0, 1)],
        "totals": dict(tot), "miss_causes": dict(causes),
        "edge_ray_coverage_of_gt": tot["gt_changed_px_on_edge_rays"] / tot["gt_changed_px"] if tot["gt_changed_px"] else None,
        "false_alarms_by_instance": [{"model": m, "instance": i, "px": n} for (m, i), n in fa_inst.most_common()],
        "instance_verdicts": dict(verdicts), "instances": instances, "objects": objects,
        "evidence_by_object": by_object, "gaussian_instance_quality": gq, "views": views, "warnings": inp.warnings,
    }


def _largest_share(ids: torch.Tensor) -> Optional[float]:
    v = ids[ids >= 0]
    if v.numel() == 0:
        return None
    return float(torch.bincount(v).max()) / float(ids.numel())


def _f(x, d=3):
    return "-" if x is None else (f"{x:.{d}f}" if isinstance(x, float) else str(x))


def markdown(r: Dict[str, Any]) -> str:
    t = r["totals"]
    L = [f"# Stage diagnosis: {r['pred']}", "",
         f"- ground truth: `{r['gt']}`; thresholds ({r['thresholds_source']}): "
         + ", ".join(f"{k}={v}" for k, v in r["thresholds"].items()),
         f"- features: {r['feature_backend']}; evidence pooled with {r['evidence_settings']}",
         f"- Gaussians {r['n_gaussians']}, instances {r['n_instances']}, largest instance's share of the Gaussians "
         f"{[_f(x) for x in r['largest_instance_share']]} (before, after)",
         f"- sample views: {r['sample_view_edge_rays']} edge rays, {r['sample_view_plenoci_rays']} PlenoCI rays", "",
         "## Masks (evaluation views, ground-truth resolution)", "",
         f"GT changed px {t.get('gt_changed_px', 0)} = hits {t.get('hit_px', 0)} + misses {t.get('miss_px', 0)}; "
         f"false alarms {t.get('false_alarm_px', 0)} of {t.get('scored_px', 0)} scored px "
         f"({t.get('false_alarm_px_unattributed', 0)} not attributable to a changed instance).", "",
         "| miss cause | px |", "|---|---|"]
    L += [f"| {k} | {v} |" for k, v in sorted(r["miss_causes"].items(), key=lambda kv: -kv[1])]
    L += ["", "| false alarms charged to (changed instance) | px |", "|---|---|"]
    L += [f"| {x['model']}:{x['instance']} | {x['px']} |" for x in r["false_alarms_by_instance"]]
    L += ["", "## Edge rays at the evaluation views", "",
          f"GT changed px that are edge rays: {t.get('gt_changed_px_on_edge_rays', 0)} "
          f"({_f(r['edge_ray_coverage_of_gt'])} of the GT changed px; edge rays cover outlines only).", "",
          "| view | GT px | hits | misses | FA | edge rays | GT px on rays | mean delta on GT changed | elsewhere |",
          "|---|---|---|---|---|---|---|---|---|"]
    L += [f"| {v['stem']} | {v['gt_changed_px']} | {v['hit_px']} | {v['miss_px']} | {v['false_alarm_px']} | "
          f"{v['edge_rays']} | {v['gt_changed_px_on_edge_rays']} | {_f(v['edge_ray_mean_delta_on_gt_changed'])} | "
          f"{_f(v['edge_ray_mean_delta_elsewhere'])} |" for v in r["views"]]
    L += ["", "## Ground-truth objects (pixels of the after capture's instance maps at the evaluation views)", "",
          "| object | name | px | GT changed px | hits | misses | FA | edge rays | mean ray delta | dominant instance "
          "| pixel recall | pixel purity |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    L += [f"| {o['object']} | {o['name'] or '-'} | {o['px']} | {o['gt_changed_px']} | {o['hit_px']} | {o['miss_px']} | "
          f"{o['false_alarm_px']} | {o['edge_rays']} | {_f(o['edge_ray_mean_delta'])} | {o['dominant_instance']} | "
          f"{_f(o['pixel_recall'])} | {_f(o['pixel_purity'])} |" for o in r["objects"]]
    gq = r["gaussian_instance_quality"]
    L += ["", "## Instance segmentation per Gaussian (plenoci_ns.eval.instances)", ""]
    if not gq.get("available"):
        L.append(f"not available: {gq.get('reason')}")
    else:
        for name in ("before", "after"):
            q = gq.get(name, {})
            L.append(f"- {name}: " + (json.dumps({k: v for k, v in q.items() if k != "capture"}, default=str)[:1500]
                                      if q.get("available") else f"not available: {q.get('reason')}"))
    if r["evidence_by_object"]:
        L += ["", "## Evidence per primitive, by ground-truth object (sample views)", "",
              "| model | object | name | Gaussians | anchors | edge rays pooled | mean anchor delta | max | PlenoCI rays "
              "| w_geo mass |", "|---|---|---|---|---|---|---|---|---|---|"]
        L += [f"| {o['model']} | {o['object']} | {o['name'] or '-'} | {o['gaussians']} | {o['anchors']} | "
              f"{o['edge_rays_pooled']} | {_f(o['mean_anchor_delta'])} | {_f(o['max_anchor_delta'])} | "
              f"{o['plenoci_rays_pooled']} | {_f(o['w_geo_mass'], 2)} |" for o in r["evidence_by_object"]]
    L += ["", "## Instances: evidence, gates and truth", "",
          f"Instance verdicts (changed vs >= 50 % of its dominant evaluation pixels GT-changed): {r['instance_verdicts']}",
          "", "| model:id | primitives | anchors | score | psi | phi | shading q | colour c | changed | failed gates | geo score | "
          "mass | mean w_geo | geometric | eval px | GT changed share | verdict |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    rows = sorted(r["instances"], key=lambda x: (-(x["eval_px"] or 0)))
    L += [f"| {x['model']}:{x['instance']} | {x['n_primitives']} | {x['n_anchors']} | {_f(x['score'])} | {_f(x['psi'])} | "
          f"{_f(x['phi'])} | {_f(x.get('shading', 1.0))} | {_f(x.get('colour'), 2)} | {x['changed']} | {', '.join(x['failed_gates']) or '-'} | "
          f"{_f(x['geo_score'])} | "
          f"{_f(x['geo_mass'], 2)} | {_f(x['mean_wgeo'])} | {x['geometric']} | {x['eval_px']} | {_f(x['gt_changed_share'])} | {x['verdict'] or '-'} |"
          for x in rows if x["eval_px"] or x["n_anchors"]]
    L += ["", "Pictures: `views/<stem>.png` (outcome colours: green hit, magenta false alarm; misses: grey nothing "
          "rendered, yellow changed instance below tau_mask, red no anchors, orange score < tau_inst, blue psi < tau_anc, "
          "pink both, brown phi < tau_phi, teal shading < tau_shade (a change of light), "
          "pale yellow colour < tau_colour (its colours did not change); a miss failing several gates "
          "with phi, shading or colour among them: white), "
          "`sample_views/<name>.png` (the diff's saved rays)."]
    if r["warnings"]:
        L += ["", "## Warnings", ""] + [f"- {w}" for w in r["warnings"]]
    return "\n".join(L) + "\n"
