"""``ns-plenoci-diff``: validate two plenoci-splat checkpoints, run the diff, write every output atomically.

Outputs in ``<output>/``:
  masks/binary|geometric|appearance/<stem>.png (0/255, PASLCD convention), masks/classes/<stem>.png (0/1/2),
  overlays/<stem>.jpg, changes.json, changed_gaussians.ply, change_channels.pt (per-Gaussian channels of both models,
  for ns-plenoci-view), evidence.pt (the per-view ray tables the evidence was pooled from, for
  ns-plenoci-eval --diagnose and ns-plenoci-calibrate; plenoci method only), report.json, report.md
"""

from __future__ import annotations

import dataclasses
import json
import platform
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch

from ..plenoptic import default_config
from ..render import Camera, Gaussians, render
from ..render.gaussians import CheckpointError, load_checkpoint_dict, resolve_checkpoint
from .detect import DEFAULT_THRESHOLDS_PATH, DiffResult, diff_models, farthest_point_sampling, load_threshold_preset, \
    preset_plenoci_config, preset_provenance
from .evidence import EvidenceConfig
from .features import FeatureConfig, FeatureExtractor
from .baselines import BaselineConfig, pairwise_2d, primitive_space

CLASS_COLORS = {1: (230, 40, 40), 2: (40, 110, 240)}  # RGB: geometric red, appearance blue


class DiffInputError(ValueError):
    """Bad input to ns-plenoci-diff; the message names the file and the fix. Raised before any work."""


@dataclass
class LoadedModel:
    name: str  # "before" / "after"
    config_path: Path
    ckpt_path: Path
    gaussians: Gaussians
    meta: Dict[str, Any]
    trainer_config: Any


def _load_trainer_config(path: Path):
    import yaml

    if not path.exists():
        raise DiffInputError(f"{path}: no such file. Pass the config.yml that `ns-train plenoci-splat` wrote "
                             "(outputs/<experiment>/plenoci-splat/<timestamp>/config.yml).")
    if path.is_dir():
        path = path / "config.yml"
        if not path.exists():
            raise DiffInputError(f"{path}: no config.yml in that folder. Pass the run folder or its config.yml.")
    try:
        return path, yaml.load(path.read_text(), Loader=yaml.Loader)
    except Exception as e:  # noqa: BLE001
        raise DiffInputError(f"{path}: cannot be read as a nerfstudio config ({type(e).__name__}: {e}).") from e


def load_model(path: Path, name: str) -> LoadedModel:
    """Load and validate one checkpoint (plenoci-splat, instance ids, world-frame record)."""
    cfg_path, tcfg = _load_trainer_config(Path(path))
    method = getattr(tcfg, "method_name", None)
    if method != "plenoci-splat":
        raise DiffInputError(f"{cfg_path}: trained by method '{method}', not plenoci-splat. ns-plenoci-diff needs "
                             "instance ids and a world-frame record: retrain with `ns-train plenoci-splat --data ...`.")
    run_dir = cfg_path.parent
    try:
        ckpt_path = resolve_checkpoint(run_dir)
        ckpt = load_checkpoint_dict(ckpt_path)
        meta = ckpt.get("plenoci")
        if not isinstance(meta, dict) or meta.get("method") != "plenoci-splat":
            raise DiffInputError(f"{ckpt_path}: no plenoci-splat metadata (ckpt['plenoci']). It was not written by "
                                 "plenoci-splat's trainer: retrain with `ns-train plenoci-splat`.")
        g = Gaussians.from_nerfstudio_checkpoint(ckpt_path)
    except CheckpointError as e:
        raise DiffInputError(str(e)) from e
    if g.instance_ids is None:
        raise DiffInputError(f"{ckpt_path}: no instance ids (_model.instance_ids). Train to the end with "
                             "plenoci-splat (ids are clustered at every checkpoint) or resume it for one step.")
    return LoadedModel(name, cfg_path, ckpt_path, g, meta, tcfg)


def check_one_frame(m0: LoadedModel, m1: LoadedModel) -> Dict[str, Any]:
    """Refuse models that are not in one world frame (what training recorded); return the shared record."""
    recs = []
    for m in (m0, m1):
        rec = m.meta.get("world_frame")
        if not isinstance(rec, dict):
            raise DiffInputError(f"{m.ckpt_path}: no world-frame record in ckpt['plenoci']['world_frame']; retrain "
                                 "with the plenoci scene-pair dataparser (`--data <pair>/{before,after}`).")
        if not rec.get("one_frame", False):
            raise DiffInputError(f"{m.ckpt_path}: trained with world_frame='{rec.get('world_frame')}' (normalised on "
                                 "its own): not in the pair's shared frame. Retrain both captures with the default "
                                 "world_frame=pair (or data).")
        recs.append(rec)
    a, b = recs
    if a.get("world_frame") != b.get("world_frame"):
        raise DiffInputError(f"{m0.ckpt_path} uses world_frame={a.get('world_frame')}, {m1.ckpt_path} uses "
                             f"{b.get('world_frame')}: retrain one of them so that both use the same.")
    Ta, Tb = np.asarray(a.get("transform")), np.asarray(b.get("transform"))
    if Ta.shape != Tb.shape or not np.allclose(Ta, Tb, atol=1e-5) or not np.isclose(a.get("scale", 0), b.get("scale", 1),
                                                                                   rtol=1e-5):
        raise DiffInputError(f"{m0.ckpt_path} and {m1.ckpt_path} were normalised differently (transform/scale differ): "
                             "they are not in one frame. Train both captures of the pair with world_frame=pair, "
                             "which normalises both with the before capture's poses.")
    if a.get("reference_sha1") != b.get("reference_sha1"):
        raise DiffInputError(f"{m0.ckpt_path} and {m1.ckpt_path} were normalised from different reference captures "
                             f"({a.get('reference')} vs {b.get('reference')}): retrain one of them.")
    return a


def eval_and_sample_cameras(after: LoadedModel, n_sample: int) -> Tuple[Dict[str, Camera], List[Camera], List[str]]:
    """Evaluation views (the after capture's test split) and FPS-chosen sample views (its train split), in the
    model frame, from the after model's own dataparser (so the same normalisation is applied)."""
    dm_cfg = after.trainer_config.pipeline.datamanager
    dp_cfg = dm_cfg.dataparser
    if getattr(dm_cfg, "data", None) is not None:  # nerfstudio's datamanager hands its data to the dataparser
        dp_cfg.data = dm_cfg.data
    data = getattr(dp_cfg, "data", None)
    if data is not None and not Path(data).exists():
        raise DiffInputError(f"{after.config_path}: its capture {data} does not exist from here. Run from the folder "
                             "training ran in, or fix `data:` in config.yml.")
    dp = dp_cfg.setup()
    outs = {}
    for split in ("train", "test"):
        try:
            outs[split] = dp.get_dataparser_outputs(split=split)
        except Exception as e:  # noqa: BLE001
            raise DiffInputError(f"{after.config_path}: cannot read the {split} views of {data} "
                                 f"({type(e).__name__}: {e}).") from e
    test = outs["test"]
    if len(test.image_filenames) == 0:
        raise DiffInputError(f"{data}: the after capture has no evaluation (test) views.")
    eval_cams = {Path(f).stem: Camera.from_nerfstudio(test.cameras, i) for i, f in enumerate(test.image_filenames)}
    train = outs["train"]
    centres = train.cameras.camera_to_worlds[:, :3, 3]
    idx = farthest_point_sampling(centres, n_sample)
    sample = [Camera.from_nerfstudio(train.cameras, i) for i in idx]
    return eval_cams, sample, [Path(train.image_filenames[i]).stem for i in idx]


@dataclass
class DiffCommandConfig:
    """Find and classify changes between two plenoci-splat checkpoints of one scene pair (PlenoCI, sec. 4)."""

    before: Path
    """config.yml (or run folder) of the model trained on the pair's before/ capture."""
    after: Path
    """config.yml (or run folder) of the model trained on the pair's after/ capture."""
    output: Path
    """Folder to write; refused if it exists unless --overwrite (results land only when complete)."""
    overwrite: bool = False
    """Replace an existing output folder (only after the new results are complete)."""
    n_sample_views: int = 20
    """After-capture training views chosen by farthest point sampling for the evidence (the paper: 20)."""
    thresholds: Path = DEFAULT_THRESHOLDS_PATH
    """Threshold preset (YAML); the default is the global preset used on every scene."""
    device: str = "auto"
    """'auto' (cuda when available), 'cuda' or 'cpu'."""
    seed: int = 0
    """Seed for everything random (determinism: same inputs and seed, same masks)."""
    grid_search: bool = False
    """Select tau_inst, tau_anc, tau_inst_geo on THIS scene against --gt (the paper's per-scene grid search); the
    report then says the thresholds were tuned on the scene. Default: the global preset."""
    gt: Optional[Path] = None
    """Ground-truth change masks for --grid-search: <pair>/after/change."""
    method: str = "plenoci"
    """'plenoci' (the paper's pipeline), or a baseline in the same harness: 'pairwise2d' (per-pixel eq. 8 on the two
    renders of each evaluation view) or 'primitive' (nearest-primitive matching by position and colour)."""
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    """Baseline thresholds (used by --method pairwise2d / primitive only)."""
    features: FeatureConfig = field(default_factory=FeatureConfig)
    """Per-ray feature backend (DINOv2 or the named fallback)."""
    evidence: EvidenceConfig = field(default_factory=EvidenceConfig)
    """Edge-ray and PlenoCI-ray evidence settings."""


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise DiffInputError("--device cuda but CUDA is not available here; use --device cpu")
    return torch.device(name)


def _save_png(path: Path, img: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def write_ply(path: Path, g: Gaussians, classes: np.ndarray, model: np.ndarray) -> None:
    """Standard 3DGS PLY (INRIA layout: x y z nx ny nz f_dc_* f_rest_* opacity scale_* rot_*) plus uint8
    ``change_class`` (1 geometric, 2 appearance) and ``model`` (0 before, 1 after) attributes."""
    n = len(g)
    rest = g.features_rest.detach().cpu().numpy()  # [N,K,3] -> channel-major [N, 3*K] as INRIA
    rest = rest.transpose(0, 2, 1).reshape(n, 3 * rest.shape[1])
    cols = [("x", g.means[:, 0]), ("y", g.means[:, 1]), ("z", g.means[:, 2])]
    arrs: List[Tuple[str, np.ndarray]] = [(k, v.detach().cpu().numpy()) for k, v in cols]
    arrs += [("nx", np.zeros(n)), ("ny", np.zeros(n)), ("nz", np.zeros(n))]
    dc = g.features_dc.detach().cpu().numpy()
    arrs += [(f"f_dc_{i}", dc[:, i]) for i in range(3)]
    arrs += [(f"f_rest_{i}", rest[:, i]) for i in range(rest.shape[1])]
    arrs += [("opacity", g.opacities.reshape(-1).detach().cpu().numpy())]
    sc = g.scales.detach().cpu().numpy()
    q = g.quats.detach().cpu().numpy()
    arrs += [(f"scale_{i}", sc[:, i]) for i in range(3)] + [(f"rot_{i}", q[:, i]) for i in range(4)]
    dtype = [(k, "<f4") for k, _ in arrs] + [("change_class", "u1"), ("model", "u1")]
    data = np.empty(n, dtype=dtype)
    for k, v in arrs:
        data[k] = v.astype(np.float32)
    data["change_class"] = classes.astype(np.uint8)
    data["model"] = model.astype(np.uint8)
    header = "ply\nformat binary_little_endian 1.0\n" + f"element vertex {n}\n"
    header += "".join(f"property float {k}\n" for k, _ in arrs)
    header += "property uchar change_class\nproperty uchar model\nend_header\n"
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(data.tobytes())


def _bbox(g: Gaussians, sel: torch.Tensor) -> List[List[float]]:
    p = g.means[sel].detach().cpu()
    return [p.min(0).values.tolist(), p.max(0).values.tolist()]


def _iou3d(a, b) -> float:
    lo = np.maximum(a[0], b[0])
    hi = np.minimum(a[1], b[1])
    inter = float(np.prod(np.clip(np.asarray(hi) - np.asarray(lo), 0, None)))
    va = float(np.prod(np.asarray(a[1]) - np.asarray(a[0])))
    vb = float(np.prod(np.asarray(b[1]) - np.asarray(b[0])))
    return inter / max(va + vb - inter, 1e-12)


def change_list(res: DiffResult, g0: Gaussians, g1: Gaussians, merge_iou: float = 0.25) -> List[Dict[str, Any]]:
    """One entry per changed instance; a before and an after instance whose 3D boxes overlap (IoU >= merge_iou)
    are one change seen by both models (e.g. a recoloured object)."""
    entries = []
    for d in res.decisions:
        if not d.changed:
            continue
        g = (g0, g1)[d.model]
        sel = g.instance_ids == d.instance
        entries.append({"model": ("before", "after")[d.model], "instance": d.instance, "class": d.cls,
                        "score": d.score, "anchor_fraction": d.psi, "geo_score": d.geo_score,
                        "mean_w_geo": d.mean_wgeo, "geo_mass": d.geo_mass, "n_primitives": int(sel.sum()),
                        "bbox": _bbox(g, sel)})
    used = set()
    out = []
    for i, e in enumerate(entries):
        if i in used:
            continue
        if e["model"] == "before":
            for j, f in enumerate(entries):
                if j not in used and j != i and f["model"] == "after" and _iou3d(e["bbox"], f["bbox"]) >= merge_iou:
                    used.add(j)
                    e = {**e, "model": "both", "instance_after": f["instance"],
                         "class": "geometric" if "geometric" in (e["class"], f["class"]) else "appearance",
                         "bbox_after": f["bbox"], "n_primitives_after": f["n_primitives"]}
                    break
        used.add(i)
        out.append(e)
    for k, e in enumerate(out):
        e["id"] = k
    return out


def run_diff(cfg: DiffCommandConfig, log=print) -> Path:
    """Validate, diff, write. Nothing existing is touched unless everything succeeded (and --overwrite)."""
    t_start = time.time()
    grid_rows = None
    out_dir = Path(cfg.output)
    if out_dir.exists() and not cfg.overwrite:
        raise DiffInputError(f"{out_dir} exists: pass --overwrite to replace it (nothing was written).")
    if cfg.grid_search and (cfg.gt is None or not Path(cfg.gt).is_dir()):
        raise DiffInputError(f"--grid-search needs --gt <pair>/after/change (got {cfg.gt}): the folder of ground-truth "
                             "masks to tune against.")
    if cfg.method not in ("plenoci", "pairwise2d", "primitive"):
        raise DiffInputError(f"--method must be plenoci, pairwise2d or primitive, got {cfg.method!r}")
    th = load_threshold_preset(Path(cfg.thresholds))
    th_source = "global preset" if Path(cfg.thresholds).resolve() == DEFAULT_THRESHOLDS_PATH.resolve() else \
        f"user file {cfg.thresholds}"
    dev = _device(cfg.device)
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    t_load = time.time()
    m0 = load_model(cfg.before, "before")
    m1 = load_model(cfg.after, "after")
    frame = check_one_frame(m0, m1)
    eval_cams, sample_cams, sample_names = eval_and_sample_cameras(m1, cfg.n_sample_views)
    t_load = time.time() - t_load
    torch.manual_seed(cfg.seed)
    g0, g1 = m0.gaussians.to(dev), m1.gaussians.to(dev)
    extractor = FeatureExtractor(dataclasses.replace(cfg.features, device=str(dev)))
    log(f"ns-plenoci-diff: {len(g0)} / {len(g1)} Gaussians, {len(sample_cams)} sample views, {len(eval_cams)} "
        f"evaluation views, features {extractor.name}, device {dev}")
    if extractor.fallback_reason:
        log(f"ns-plenoci-diff: WARNING feature fallback in use ({extractor.name}): {extractor.fallback_reason}")
    pcfg = preset_plenoci_config(Path(cfg.thresholds), default_config())  # a calibrated preset may set tau2, T
    from rich.progress import Progress

    ecams = {k: c.to(device=dev) for k, c in eval_cams.items()}
    if cfg.method == "plenoci":
        with Progress() as prog:
            tasks = {}

            def progress(stage, i, n):
                if stage not in tasks:
                    tasks[stage] = prog.add_task(stage, total=n)
                prog.update(tasks[stage], completed=i)

            res = diff_models(g0, g1, [c.to(device=dev) for c in sample_cams], ecams, extractor, th, cfg.evidence,
                              pcfg, progress=progress)
        if cfg.grid_search:
            from .detect import gate
            from .gating import indicators
            from .grid import grid_search
            from .masks import render_change_masks

            t0 = time.time()
            th, grid_rows = grid_search(g0, g1, res.evidence, ecams, Path(cfg.gt), th)
            th_source = f"tuned on this scene (grid search against {cfg.gt})"
            changed, geometric, decisions = gate(g0, g1, res.evidence, th)
            ind = [indicators(c, g).to(dev) for c, g in zip(changed, geometric)]
            res = dataclasses.replace(res, thresholds=th, changed=changed, geometric=geometric, decisions=decisions,
                                      masks={k: render_change_masks(g0, ind[0], g1, ind[1], c, th.tau_mask)
                                             for k, c in ecams.items()})
            res.seconds["grid_search"] = time.time() - t0
    else:
        t0 = time.time()
        masks = pairwise_2d(g0, g1, ecams, extractor, cfg.baseline) if cfg.method == "pairwise2d" else \
            primitive_space(g0, g1, ecams, cfg.baseline)
        n0, n1 = len(g0), len(g1)
        z = torch.zeros
        res = DiffResult(evidence=None, thresholds=th, changed=(z(n0, dtype=torch.bool), z(n1, dtype=torch.bool)),
                         geometric=(z(n0, dtype=torch.bool), z(n1, dtype=torch.bool)), decisions=[], masks=masks,
                         seconds={"masks": time.time() - t0})
    t_write = time.time()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        _write_outputs(tmp, res, g0, g1, eval_cams, dev)
        changes = change_list(res, g0, g1)
        (tmp / "changes.json").write_text(json.dumps(changes, indent=2))
        from .gating import indicators

        torch.save({"before": indicators(res.changed[0], res.geometric[0]).cpu(),
                    "after": indicators(res.changed[1], res.geometric[1]).cpu(),
                    "channels": ["changed", "geometric", "appearance"]}, tmp / "change_channels.pt")
        # diagnostics / calibration hook: the ray tables the evidence was pooled from (ns-plenoci-eval --diagnose,
        # ns-plenoci-calibrate); see plenoci_ns/change/evidence.py
        if res.evidence is not None:
            from .evidence import save_evidence

            save_evidence(tmp / "evidence.pt", res.evidence, g0, g1, cfg.evidence, pcfg, sample_names)
        cls0 = np.where(res.changed[0].cpu().numpy(), np.where(res.geometric[0].cpu().numpy(), 1, 2), 0)
        cls1 = np.where(res.changed[1].cpu().numpy(), np.where(res.geometric[1].cpu().numpy(), 1, 2), 0)
        sel0, sel1 = cls0 > 0, cls1 > 0
        gcat = Gaussians(*(torch.cat([a[torch.as_tensor(sel0, device=a.device)], b[torch.as_tensor(sel1, device=b.device)]])
                           for a, b in [(g0.means, g1.means), (g0.quats, g1.quats), (g0.scales, g1.scales),
                                        (g0.opacities.reshape(-1, 1), g1.opacities.reshape(-1, 1)),
                                        (g0.features_dc, g1.features_dc), _pad_rest(g0, g1)]))
        write_ply(tmp / "changed_gaussians.ply", gcat, np.concatenate([cls0[sel0], cls1[sel1]]),
                  np.concatenate([np.zeros(int(sel0.sum())), np.ones(int(sel1.sum()))]))
        seconds = {"load_and_validate": t_load, **res.seconds}
        seconds["write"] = time.time() - t_write
        seconds["total"] = time.time() - t_start
        report = {
            "before": str(m0.config_path), "after": str(m1.config_path),
            "checkpoints": [str(m0.ckpt_path), str(m1.ckpt_path)],
            "method": cfg.method, "grid_search": grid_rows,
            "thresholds": th.to_dict() if cfg.method == "plenoci" else dataclasses.asdict(cfg.baseline),
            "thresholds_source": th_source if cfg.method == "plenoci" else "baseline defaults (BaselineConfig)",
            "thresholds_provenance": preset_provenance(Path(cfg.thresholds)) if cfg.method == "plenoci" else None,
            "plenoci": pcfg.to_dict(), "evidence": dataclasses.asdict(cfg.evidence),
            "feature_backend": extractor.describe(),
            "mask_source": {"before": m0.meta.get("masks"), "after": m1.meta.get("masks")},
            "oracle": bool((m0.meta.get("masks") or {}).get("oracle") or (m1.meta.get("masks") or {}).get("oracle")),
            "world_frame": frame, "sample_views": sample_names, "evaluation_views": list(eval_cams),
            "resolution": [next(iter(eval_cams.values())).width, next(iter(eval_cams.values())).height],
            "n_gaussians": [len(g0), len(g1)], "n_changes": len(changes),
            "n_edge_rays": res.evidence.n_edge_rays if res.evidence else None,
            "n_plenoci_rays": res.evidence.n_plenoci_rays if res.evidence else None,
            "seconds": seconds, "device": str(dev),
            "gpu": torch.cuda.get_device_name(dev) if dev.type == "cuda" else None,
            "peak_gpu_memory_gib": (torch.cuda.max_memory_allocated(dev) / 2**30) if dev.type == "cuda" else None,
            "host": platform.node(), "torch": torch.__version__, "seed": cfg.seed,
            "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
        (tmp / "report.json").write_text(json.dumps(report, indent=2, default=str))
        (tmp / "report.md").write_text(_report_md(report, changes))
        if out_dir.exists():
            shutil.rmtree(out_dir)
        tmp.rename(out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log(f"ns-plenoci-diff: {len(changes)} changes -> {out_dir}/ ({seconds['total']:.1f} s)")
    return out_dir


def _pad_rest(g0: Gaussians, g1: Gaussians):
    K = max(g0.features_rest.shape[1], g1.features_rest.shape[1])

    def pad(r):
        return torch.cat([r, r.new_zeros(r.shape[0], K - r.shape[1], 3)], 1)

    return pad(g0.features_rest), pad(g1.features_rest)


def _write_outputs(tmp: Path, res: DiffResult, g0: Gaussians, g1: Gaussians, eval_cams: Dict[str, Camera], dev):
    for stem, m in res.masks.items():
        for k in ("binary", "geometric", "appearance"):
            _save_png(tmp / "masks" / k / f"{stem}.png", (m[k].cpu().numpy() * 255).astype(np.uint8))
        cls = m["classes"].cpu().numpy()
        _save_png(tmp / "masks" / "classes" / f"{stem}.png", cls.astype(np.uint8))
        rgb = render(g1, eval_cams[stem].to(device=dev))["rgb"].clamp(0, 1).cpu().numpy()
        img = (rgb * 255).astype(np.float32)
        for c, col in CLASS_COLORS.items():
            sel = cls == c
            img[sel] = 0.45 * img[sel] + 0.55 * np.asarray(col, dtype=np.float32)
        import cv2

        (tmp / "overlays").mkdir(exist_ok=True)
        cv2.imwrite(str(tmp / "overlays" / f"{stem}.jpg"), img.round().astype(np.uint8)[..., ::-1],
                    [cv2.IMWRITE_JPEG_QUALITY, 92])


def _report_md(r: Dict[str, Any], changes: List[Dict[str, Any]]) -> str:
    lines = [f"# ns-plenoci-diff report ({r['date']}, method {r['method']})", "",
             f"- before: `{r['before']}`", f"- after: `{r['after']}`",
             f"- thresholds ({r['thresholds_source']}): " + ", ".join(f"{k}={v}" for k, v in r["thresholds"].items()),
             f"- feature backend: {r['feature_backend']['name']}"
             + (f" (fallback because: {r['feature_backend']['fallback_reason']})" if r["feature_backend"].get("fallback_reason") else ""),
             f"- mask source: before {((r['mask_source']['before'] or {}).get('source'))}, after "
             f"{((r['mask_source']['after'] or {}).get('source'))}" + (" -- ORACLE instance masks" if r["oracle"] else ""),
             f"- resolution {r['resolution'][0]}x{r['resolution'][1]}, {len(r['sample_views'])} sample views, "
             f"{len(r['evaluation_views'])} evaluation views, device {r['device']}" + (f" ({r['gpu']})" if r["gpu"] else ""),
             "", "## Timings (s)", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.2f} |" for k, v in r["seconds"].items()]
    if r.get("peak_gpu_memory_gib") is not None:
        lines += ["", f"Peak GPU memory (torch allocator): {r['peak_gpu_memory_gib']:.2f} GiB"]
    lines += ["", f"## Changes ({len(changes)})", "", "| id | class | model | score | anchor fraction | primitives |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {c['id']} | {c['class']} | {c['model']} | {c['score']:.3f} | {c['anchor_fraction']:.3f} | "
              f"{c['n_primitives']} |" for c in changes]
    return "\n".join(lines) + "\n"
