"""The instance layer against ground truth: per-Gaussian object labels and per-object purity / recall (issue 10).

The synthetic captures write a ground-truth instance map per frame (``instance_path`` in ``transforms.json``,
uint8/uint16 ids; see docs/data.md). A Gaussian's ground-truth object is found by voting: every pixel of every
given view votes for the object its map shows, into the Gaussian that dominates that pixel (``argmax alpha_i T_i``,
the same primitive the change pipeline pools evidence into, paper sec. 4.1), with the dominant weight
``alpha_i T_i`` as the vote. Gaussians that dominate no pixel get no label (-1) and are left out of the scores.

For each ground-truth object ``o`` (background ids excluded), with ``G_o`` its labelled Gaussians and ``p(o)``
the predicted instance holding most of them:

- recall ``|G_o & P_p(o)| / |G_o|`` (how much of the object one instance holds),
- purity ``|G_o & P_p(o)| / |P_p(o) & labelled|`` (how much of that instance is the object),
- ``merged_into_background``: ``p(o)`` is also the instance holding most of a background id's Gaussians.

Background and support surfaces (environment, ground, table) may share one instance; objects must not be merged
into them (issue 10's goal: purity >= 0.8 and recall >= 0.8 per object, none merged into the background).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch
from torch import Tensor

from ..change.run import open_run, run_dataparser_outputs
from ..render import Camera, Gaussians, render
from ..splat.instance import cluster_instances, mask_votes
from ..splat.masks import compute_masks, unbanded
from ..splat.runs import load_run_config


@dataclass
class InstanceView:
    """One view with its ground-truth instance map ([H, W] int64 ids at the camera's resolution)."""

    stem: str
    camera: Camera
    instance: np.ndarray


def read_instance_map(path: Path) -> np.ndarray:
    """[H, W] int64 ids of a uint8/uint16 instance PNG."""
    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if im is None:
        raise FileNotFoundError(f"{path}: cannot be read as an instance map (uint8/uint16 PNG)")
    if im.ndim == 3:
        raise ValueError(f"{path}: instance maps are single-channel id images, this one has {im.shape[2]} channels")
    return im.astype(np.int64)


def instance_paths(capture: Path) -> Dict[str, Path]:
    """stem -> instance map path of every frame of ``capture/transforms.json`` that has ``instance_path``."""
    meta = json.loads((Path(capture) / "transforms.json").read_text())
    out = {}
    for fr in meta.get("frames", []):
        if "instance_path" in fr:
            out[Path(fr["file_path"]).stem] = Path(capture) / fr["instance_path"]
    return out


def load_instance_views(capture: Path, cameras: Dict[str, Camera]) -> List[InstanceView]:
    """Pair ``cameras`` (stem -> camera in the model's frame) with the capture's ground-truth instance maps.
    Maps of another size than the camera are resampled with nearest neighbour (same aspect ratio required)."""
    paths = instance_paths(capture)
    missing = [s for s in cameras if s not in paths]
    if missing:
        raise FileNotFoundError(f"{capture}/transforms.json: no instance_path for {len(missing)} view(s) "
                                f"(e.g. {missing[0]}); ground-truth instance maps come with `ns-plenoci-synth` data")
    views = []
    for stem, cam in cameras.items():
        m = read_instance_map(paths[stem])
        if m.shape != (cam.height, cam.width):
            if abs(m.shape[1] / m.shape[0] - cam.width / cam.height) > 1e-3:
                raise ValueError(f"{paths[stem]}: {m.shape[1]}x{m.shape[0]} map for a {cam.width}x{cam.height} view")
            m = cv2.resize(m.astype(np.int32), (cam.width, cam.height), interpolation=cv2.INTER_NEAREST).astype(np.int64)
        views.append(InstanceView(stem, cam, m))
    return views


@torch.no_grad()
def gaussian_gt_votes(gaussians: Gaussians, views: Sequence[InstanceView], *, backend: str = "auto",
                      culling: str = "gsplat") -> Tensor:
    """[N, K] vote mass of each Gaussian for each ground-truth id (K = largest id + 1), summed over ``views``."""
    K = 1 + max(int(v.instance.max()) for v in views) if views else 1
    votes = torch.zeros(len(gaussians), K, dtype=torch.float64)
    for v in views:
        out = render(gaussians, v.camera.to(gaussians.device), backend=backend, culling=culling)
        dom = out["dominant_id"].reshape(-1).cpu()
        w = out["dominant_weight"].reshape(-1).double().cpu()
        gt = torch.from_numpy(v.instance.reshape(-1))
        ok = (dom >= 0) & (gt >= 0)
        votes.view(-1).index_add_(0, dom[ok] * K + gt[ok], w[ok])
    return votes


def gaussian_gt_labels(gaussians: Gaussians, views: Sequence[InstanceView], **kw) -> Tuple[Tensor, Tensor]:
    """(labels [N] int64, mass [N]): each Gaussian's ground-truth id by weighted vote (-1: dominates no pixel)."""
    votes = gaussian_gt_votes(gaussians, views, **kw)
    mass, labels = votes.max(dim=1)
    labels = torch.where(mass > 0, labels, torch.full_like(labels, -1))
    return labels, votes.sum(dim=1)


def instance_report(pred_ids: Tensor, gt_labels: Tensor, background_ids: Iterable[int], *,
                    names: Optional[Dict[int, str]] = None, min_gaussians: int = 5,
                    min_purity: float = 0.8, min_recall: float = 0.8) -> Dict:
    """Per-object purity / recall of predicted instance ids against per-Gaussian ground-truth labels.

    Args:
        pred_ids: [N] predicted instance id per Gaussian.
        gt_labels: [N] ground-truth id per Gaussian (-1: unlabelled, left out).
        background_ids: ground-truth ids of background and support surfaces (environment, ground, table).
        names: optional id -> name for the table.
        min_gaussians: objects with fewer labelled Gaussians are listed but not scored (``scored: False``).
        min_purity, min_recall: the goal an object must reach to count as ``ok``.

    Returns:
        dict with ``objects`` (one row per ground-truth object), ``largest_instance_share`` (over all Gaussians),
        ``num_instances``, ``num_labelled``, ``objects_ok`` / ``objects_scored``, ``min_purity``, ``min_recall``,
        ``any_merged_into_background``.
    """
    pred = pred_ids.reshape(-1).long().cpu().numpy()
    gt = gt_labels.reshape(-1).long().cpu().numpy()
    if pred.shape != gt.shape:
        raise ValueError(f"pred_ids has {pred.size} entries, gt_labels {gt.size}: one per Gaussian in both")
    bg = set(int(b) for b in background_ids)
    lab = gt >= 0
    n = pred.size
    counts = np.bincount(pred, minlength=1) if n else np.zeros(1, int)
    lab_counts = np.bincount(pred[lab], minlength=counts.size) if lab.any() else np.zeros(counts.size, int)
    bg_instances = set()
    for b in bg:
        sel = gt == b
        if sel.sum() >= min_gaussians:
            bg_instances.add(int(np.bincount(pred[sel]).argmax()))
    rows = []
    for o in sorted(set(gt[lab].tolist()) - bg):
        sel = gt == o
        n_o = int(sel.sum())
        p = int(np.bincount(pred[sel]).argmax())
        inter = int((pred[sel] == p).sum())
        rows.append({
            "id": int(o), "name": (names or {}).get(int(o), str(o)), "gaussians": n_o, "instance": p,
            "recall": inter / n_o, "purity": inter / max(int(lab_counts[p]), 1),
            "merged_into_background": p in bg_instances, "scored": n_o >= min_gaussians,
        })
    for r in rows:
        r["ok"] = bool(r["scored"] and r["purity"] >= min_purity and r["recall"] >= min_recall
                       and not r["merged_into_background"])
    scored = [r for r in rows if r["scored"]]
    return {
        "objects": rows,
        "num_gaussians": int(n),
        "num_labelled": int(lab.sum()),
        "num_instances": int((counts > 0).sum()),
        "largest_instance_share": float(counts.max() / n) if n else 0.0,
        "background_instances": sorted(bg_instances),
        "objects_scored": len(scored),
        "objects_ok": sum(r["ok"] for r in scored),
        "min_purity": min((r["purity"] for r in scored), default=float("nan")),
        "min_recall": min((r["recall"] for r in scored), default=float("nan")),
        "mean_purity": float(np.mean([r["purity"] for r in scored])) if scored else float("nan"),
        "mean_recall": float(np.mean([r["recall"] for r in scored])) if scored else float("nan"),
        "any_merged_into_background": any(r["merged_into_background"] for r in scored),
    }


def report_markdown(rep: Dict, title: str = "instances") -> str:
    """The report as a markdown table."""
    lines = [f"### {title}", "",
             f"{rep['num_instances']} instances over {rep['num_gaussians']} Gaussians ({rep['num_labelled']} labelled); "
             f"largest instance {100 * rep['largest_instance_share']:.1f} %; objects ok (purity and recall >= 0.8, "
             f"not merged into the background): {rep['objects_ok']} / {rep['objects_scored']}", "",
             "| object | id | Gaussians | instance | purity | recall | merged into background |",
             "|---|---|---|---|---|---|---|"]
    for r in rep["objects"]:
        flag = "yes" if r["merged_into_background"] else "no"
        note = "" if r["scored"] else " (too few to score)"
        lines.append(f"| {r['name']}{note} | {r['id']} | {r['gaussians']} | {r['instance']} | {r['purity']:.2f} | "
                     f"{r['recall']:.2f} | {flag} |")
    return "\n".join(lines) + "\n"


BACKGROUND_NAME_WORDS = ("environment", "ground", "floor", "wall", "ceiling", "table", "background")


def background_ids_of_pair(pair_dir: Path) -> Tuple[List[int], Dict[int, str]]:
    """(background ids, id -> name) from ``pair.json``: its ``instance_record`` (``ns-plenoci-synth --suite``:
    environment, background and support ids) when present, else every id whose name contains one of
    ``BACKGROUND_NAME_WORDS`` (the environment, the ground, support surfaces)."""
    info = json.loads((Path(pair_dir) / "pair.json").read_text())
    names = {int(k): str(v) for k, v in (info.get("instances") or {}).items()}
    rec = info.get("instance_record")
    if isinstance(rec, dict) and "background_ids" in rec:
        ids = {int(i) for i in rec.get("background_ids", [])} | {int(i) for i in rec.get("support_ids", [])}
        if rec.get("environment_id") is not None:
            ids.add(int(rec["environment_id"]))
        return sorted(ids), names
    return sorted(i for i, nm in names.items() if any(w in nm.lower() for w in BACKGROUND_NAME_WORDS)), names


def trainer_views(trainer_config, split: str = "train") -> Tuple[Path, Dict[str, Camera]]:
    """(capture folder, stem -> camera in the model's frame) of a run's ``split`` views, through the run's own
    dataparser (the normalisation training applied). ``trainer_config`` is the run's loaded config.yml."""
    capture, outs = _split_outputs(trainer_config, split)
    cams = {Path(f).stem: Camera.from_nerfstudio(outs.cameras, i) for i, f in enumerate(outs.image_filenames)}
    return capture, cams


def _split_outputs(trainer_config, split: str):
    """(capture folder, dataparser outputs of ``split``) through the run's own dataparser (`run_dataparser_outputs`)."""
    outs = run_dataparser_outputs(trainer_config, (split,))[split]
    return Path(trainer_config.pipeline.datamanager.dataparser.data), outs


def run_views(config_path: Path, split: str = "train") -> Tuple[Path, Dict[str, Camera]]:
    """:func:`trainer_views` of a trained run given by its config.yml (or folder); reads no checkpoint."""
    return trainer_views(load_run_config(Path(config_path))[1], split)


def run_mask_views(trainer_config, log=lambda msg: None, vote_masks: Optional[str] = None
                   ) -> List[Tuple[Camera, np.ndarray]]:
    """The training views of a run with its instance masks, as (camera, [H, W] mask) pairs, for re-clustering a
    checkpoint with ``clustering.merge_by_masks`` (``bench_instances.py --recluster``, ``recluster_runs.py``): the
    masks the trainer's clustering votes with (``vote_masks``, default the run's ``clustering.vote_masks``:
    'unbanded' = its classical segmentation without the boundary band, 'training' = the loss's masks). They come
    from the capture's mask cache, computed again where the cache lacks them."""
    dm_cfg = trainer_config.pipeline.datamanager
    capture, outs = _split_outputs(trainer_config, "train")
    cams = outs.cameras
    files = [Path(f) for f in outs.image_filenames]
    meta = outs.metadata or {}

    def image(i: int) -> np.ndarray:
        im = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
        if im is None:
            raise FileNotFoundError(f"{files[i]}: training image cannot be read")
        return cv2.cvtColor(im, cv2.COLOR_BGR2RGB)

    intr = [(float(cams.fx[i]), float(cams.fy[i]), float(cams.cx[i]), float(cams.cy[i])) for i in range(len(files))]
    which = vote_masks or getattr(trainer_config.pipeline.model.clustering, "vote_masks", "unbanded")
    mcfg = unbanded(dm_cfg.masks) if which == "unbanded" else dm_cfg.masks
    ms = compute_masks(mcfg, capture, files, image, instance_paths=meta.get("instance_filenames"),
                       depth_paths=meta.get("depth_filenames"), intrinsics=intr, log=log)
    return [(Camera.from_nerfstudio(cams, i), ms.masks[i]) for i in range(len(files))]


def recluster_run(gaussians: Gaussians, trainer_config, config=None) -> Tensor:
    """[N] instance ids of a trained run's ``gaussians`` under the clustering ``config`` (default: the run's saved
    ``clustering``), with the run's own training views and masks (`run_mask_views`) voting when
    ``config.merge_by_masks``: the saved-run path of what the trainer does when it saves a checkpoint
    (``bench_instances.py --recluster``, ``recluster_runs.py``)."""
    ccfg = config if config is not None else trainer_config.pipeline.model.clustering
    votes = None
    if ccfg.merge_by_masks:
        votes = mask_votes(gaussians, run_mask_views(trainer_config, vote_masks=ccfg.vote_masks), backend="auto",
                           culling="gsplat", sh_degree=0)
    return cluster_instances(gaussians.means, gaussians.features, gaussians.opacity(), ccfg, votes=votes)


def evaluate_run_instances(config_path: Path, *, split: str = "train", pred_ids: Optional[Tensor] = None,
                           gaussians: Optional[Gaussians] = None, backend: str = "auto") -> Dict:
    """Instance report of a trained run against its capture's ground-truth instance maps (``split`` views).
    ``pred_ids`` overrides the checkpoint's ids (e.g. to score another clustering of the same Gaussians)."""
    capture, cams = run_views(config_path, split)
    g = gaussians if gaussians is not None else open_run(Path(config_path)).gaussians
    views = load_instance_views(capture, cams)
    labels, _ = gaussian_gt_labels(g, views, backend=backend)
    bg, names = background_ids_of_pair(capture.parent)
    rep = instance_report(g.instance_ids if pred_ids is None else pred_ids, labels, bg, names=names)
    rep["capture"] = str(capture)
    rep["views"] = f"{len(views)} {split} views"
    rep["gt_labels"] = labels
    return rep
