"""Change detection and classification between two instance-aware 3DGS models (paper sec. 4).

``diff_models`` is the algorithm on in-memory models and cameras (sample views for evidence, evaluation views
for masks); ``plenoci_ns.change.run`` wraps it for checkpoints and writes the outputs of ``ns-plenoci-diff``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch
from torch import Tensor

from ..plenoptic import PlenoCIConfig, default_config
from ..render import Camera, Gaussians
from ..resources import data_dir
from ..sampling import farthest_point_sampling as _fps
from .changes import GroupingConfig, ModelGeometry, appearance_ids, geometric_ids, group_changes
from .evidence import Evidence, EvidenceConfig, ModelEvidence, gather_evidence, views_containing
from .gating import (PRESET_PATH, InstanceDecision, Thresholds, gate_model, indicators, kept_gaussians, model_occupancy,
                     read_preset_yaml)
from .instance_check import InstanceCheckConfig, gating_ids
from .masks import render_change_masks

DEFAULT_THRESHOLDS_PATH = PRESET_PATH
PRESET_PLENOCI_KEYS = ("tau2", "temperature")
"""PlenoCI settings a threshold preset may carry (they only change the PlenoCI rays' w_geo and mask, sec. 4.2)."""


def load_threshold_preset(path: Path = DEFAULT_THRESHOLDS_PATH) -> Thresholds:
    """A threshold preset (default: the global one, for every scene). Keys it omits take the global preset's."""
    data = read_preset_yaml(path).get("thresholds", {}) or {}
    known = set(Thresholds.__dataclass_fields__)
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{path}: unknown threshold keys {unknown}; valid: {sorted(known)}")
    return Thresholds(**data)


def preset_plenoci_config(path: Path, base: PlenoCIConfig) -> PlenoCIConfig:
    """``base`` with the preset's optional ``plenoci:`` overrides (only tau2 and temperature; written by
    ns-plenoci-calibrate when it fits them). The global preset carries none: configs/plenoci.yaml holds them."""
    data = read_preset_yaml(path).get("plenoci") or {}
    unknown = sorted(set(data) - set(PRESET_PLENOCI_KEYS))
    if unknown:
        raise ValueError(f"{path}: a threshold preset may set only {list(PRESET_PLENOCI_KEYS)} under 'plenoci:', "
                         f"got {unknown} (the other PlenoCI settings live in configs/plenoci.yaml)")
    return dataclasses.replace(base, **{k: float(v) for k, v in data.items()})


def preset_provenance(path: Path) -> Optional[dict]:
    """The preset's ``provenance:`` mapping (how and on what it was fitted), or None."""
    return read_preset_yaml(path).get("provenance")


def farthest_point_sampling(points: Tensor, k: int, start: int = 0) -> List[int]:
    """Indices of ``k`` points chosen greedily farthest from those already chosen (first: ``start``), sorted
    (:func:`plenoci_ns.sampling.farthest_point_sampling` in pick order)."""
    return sorted(int(i) for i in _fps(points, k, start))


@dataclass
class DiffResult:
    evidence: Evidence
    thresholds: Thresholds
    changed: Tuple[Tensor, Tensor]  # per model [N_t] bool
    geometric: Tuple[Tensor, Tensor]
    decisions: List[InstanceDecision]
    masks: Dict[str, Dict[str, Tensor]] = field(default_factory=dict)  # eval view name -> masks
    seconds: Dict[str, float] = field(default_factory=dict)
    instance_paths: List[Dict] = field(default_factory=list)  # per model: which ids the gating used, and why
    gating_ids: Tuple[Optional[Tensor], Optional[Tensor]] = (None, None)  # per model: those ids
    changes: List[Dict[str, Any]] = field(default_factory=list)  # physical changes (changes.json entries)
    change_ids: Tuple[Optional[np.ndarray], Optional[np.ndarray]] = (None, None)  # per Gaussian: its change id or -1
    dropped: List[Dict[str, Any]] = field(default_factory=list)  # fragments dropped by the grouping
    occupancy: List[Dict[str, Any]] = field(default_factory=list)  # per model: gating.model_occupancy, and its name


@dataclass
class Decided:
    """The final per-Gaussian decision of both models: what every output (masks, PLY, changes.json) shows."""

    changed: Tuple[Tensor, Tensor]  # per model [N_t] bool
    geometric: Tuple[Tensor, Tensor]  # per model [N_t] bool, subset of changed
    decisions: List[InstanceDecision]  # per instance with anchors (sec. 4.1-4.2 gates)
    changes: List[Dict[str, Any]]
    change_ids: Tuple[np.ndarray, np.ndarray]
    dropped: List[Dict[str, Any]]


def trim_sets(geometry: ModelGeometry, ids: Sequence[Tensor], opacities: Sequence[Tensor],
              th: Thresholds) -> Optional[Tuple[Tensor, Tensor]]:
    """Per model [N_t] bool on the CPU: the Gaussians the per-Gaussian trim never marks (``gating.kept_gaussians``
    over the Gaussians with an id and opacity >= min_opacity), or None when the trim is off (``trim_colour`` 0) or
    ``geometry`` has no partners. The one place :func:`decide` and ``grid.PairData`` take them from."""
    if th.trim_colour <= 0 or geometry.gap is None or geometry.partner_rgb is None:
        return None
    out = []
    for t in (0, 1):
        counted = (ids[t].cpu() >= 0) & (opacities[t].detach().cpu().reshape(-1) >= th.min_opacity)
        out.append(kept_gaussians(geometry.rgb[t], geometry.partner_rgb[t], geometry.gap[t], counted,
                                  th.vacancy_radius, th.trim_colour))
    return out[0], out[1]


def mutual_test(dec: List, changed: List[Tensor], geometric: List[Tensor], ids: Sequence[Tensor],
                opacities: Sequence[Tensor], th: Thresholds, partner_index: Tuple[np.ndarray, np.ndarray]):
    """The mutual test (``gating`` module docstring): set each changed decision's ``mutual`` share -- of its counted
    Gaussians, those whose partner (``partner_index[t]``, -1: none) the other model's gates marked -- and unmark the
    instances it fails (``InstanceDecision.unmarked_by_mutual``). Both shares are read from the gates' marks before
    any instance is unmarked. Returns the (changed, geometric) per-Gaussian masks of both models."""
    marked = [c.detach().cpu().numpy().astype(bool) for c in changed]
    idn = [i.detach().cpu().numpy().reshape(-1) for i in ids]
    counted = [o.detach().cpu().numpy().reshape(-1) >= th.min_opacity for o in opacities]
    out_c, out_g = list(changed), list(geometric)  # replaced, never written in place
    for d in dec:
        if not d.changed:
            continue
        t = d.model
        inst = idn[t] == d.instance
        p = partner_index[t][inst & counted[t]]
        p = p[p >= 0]
        d.mutual = float(marked[1 - t][p].mean()) if p.size else 0.0
        if d.unmarked_by_mutual(th):
            d.changed = d.geometric = False
            drop = torch.as_tensor(inst, device=out_c[t].device)
            out_c[t] = out_c[t] & ~drop
            out_g[t] = out_g[t] & ~drop
    return out_c, out_g


def decide(models: Sequence[ModelEvidence], ids: Sequence[Tensor], opacities: Sequence[Tensor], th: Thresholds,
           geometry: ModelGeometry, grouping: Optional[GroupingConfig] = None) -> Decided:
    """Gate every instance of both models (``gating.gate_model``: eq. 11-12 with the anchor rules) and group the
    decisions into physical changes (``changes.group_changes``); then make every Gaussian agree with its change:
    dropped fragments unmarked, a move paired across classes geometric on both sides, a same-place change
    classified once from both sides' pooled PlenoCI evidence. The diff, the per-scene grid search and
    ns-plenoci-calibrate all score exactly this. ``geometry.ids`` must be the ``ids`` gated on."""
    changed, geometric, dec = [], [], []
    for t in (0, 1):
        c, g, d = gate_model(models[t], ids[t], opacities[t], th, t, gap=None if geometry.gap is None else geometry.gap[t],
                             shade_rgb=geometry.shade(t))
        changed.append(c)
        geometric.append(g)
        dec.extend(d)
    if th.tau_mutual > 0 and geometry.partner_index is not None:
        changed, geometric = mutual_test(dec, changed, geometric, ids, opacities, th, geometry.partner_index)
    changes, cid, dropped = group_changes(dec, None, None, None, grouping, tau_wgeo=th.tau_wgeo, geometry=geometry,
                                          tau_vac=th.tau_vac)
    cid = list(cid)
    regeo, reapp = geometric_ids(changes), appearance_ids(changes)
    out_c, out_g = [], []
    for c, g, i in zip(changed, geometric, cid):
        kept = c & torch.as_tensor(i >= 0, device=c.device)
        g = (g | torch.as_tensor(np.isin(i, regeo), device=g.device)) & ~torch.as_tensor(np.isin(i, reapp),
                                                                                          device=g.device)
        out_c.append(kept)
        out_g.append(g & kept)
    same = trim_sets(geometry, ids, opacities, th)
    if same is not None:  # the per-Gaussian trim (gating module docstring)
        for t, side in enumerate(("before", "after")):
            s = same[t].to(out_c[t].device)
            trimmed = (out_c[t] & s).cpu().numpy()
            for e in changes:  # what the trim took from each change, so changes.json says it
                if side in e:
                    e[side]["n_trimmed"] = int((trimmed & (cid[t] == e["id"])).sum())
            cid[t] = np.where(trimmed, -1, cid[t])
            out_c[t] = out_c[t] & ~s
            out_g[t] = out_g[t] & ~s
    return Decided((out_c[0], out_c[1]), (out_g[0], out_g[1]), dec, changes, (cid[0], cid[1]), dropped)


def diff_models(g0: Gaussians, g1: Gaussians, sample_cams: Sequence[Camera], eval_cams: Dict[str, Camera],
                extractor, thresholds: Optional[Thresholds] = None, evidence_cfg: Optional[EvidenceConfig] = None,
                plenoci_cfg: Optional[PlenoCIConfig] = None, backend: str = "auto",
                progress: Optional[Callable[[str, int, int], None]] = None,
                instance_check: Optional[InstanceCheckConfig] = None,
                gating: Optional[Sequence[Tuple[Tensor, Dict]]] = None,
                record: Optional[Mapping[str, Any]] = None, grouping: Optional[GroupingConfig] = None,
                train_cams: Optional[Tuple[Sequence[Camera], Sequence[Camera]]] = None) -> DiffResult:
    """Detect and classify changes between ``g0`` (before) and ``g1`` (after), both in one world frame.

    ``sample_cams`` are the views where evidence is gathered (the paper: 20 after-capture training views by
    farthest point sampling), ``eval_cams`` the views where masks are rendered (name -> camera).
    ``instance_check`` says when the gating uses spatial superpoints instead of collapsed instance ids
    (``change.instance_check``); the path taken is in ``DiffResult.instance_paths``. ``gating`` passes the
    (ids, record) that ``gating_ids`` already returned for both models, so they are not computed again.
    ``record`` is the pair's world-frame record (``changes.json`` boxes; identity when None), ``grouping`` how
    decisions become physical changes: the masks show the final decision (:func:`decide`). ``train_cams``, both
    captures' training cameras (before, after), give each primitive its count of the other capture's views
    (``EvidenceConfig.min_other_views``, which needs them; kept in the evidence either way).
    """
    th = thresholds or load_threshold_preset()
    pcfg = plenoci_cfg or default_config()
    t0 = time.time()
    other_views = None
    if train_cams is not None:  # g0 against the after capture's views, g1 against the before capture's
        other_views = [views_containing(g.means.detach(), cams)
                       for g, cams in ((g0, train_cams[1]), (g1, train_cams[0]))]
    ev = gather_evidence(g0, g1, sample_cams, extractor, evidence_cfg, pcfg,
                         progress=None if progress is None else (lambda i, n: progress("evidence", i, n)),
                         other_views=other_views)
    t1 = time.time()
    chk = instance_check or InstanceCheckConfig()
    picked = list(gating) if gating is not None else [gating_ids(g, chk) for g in (g0, g1)]
    ids = (picked[0][0], picked[1][0])
    geometry = ModelGeometry.of(*(dataclasses.replace(g, instance_ids=i) for g, i in zip((g0, g1), ids)), record or {})
    d = decide(ev.models, ids, (g0.opacity(), g1.opacity()), th, geometry, grouping)
    changed, geometric = d.changed, d.geometric
    t2 = time.time()
    ind = [indicators(c, g) for c, g in zip(changed, geometric)]
    masks = {}
    for i, (name, cam) in enumerate(eval_cams.items()):
        masks[name] = render_change_masks(g0, ind[0].to(g0.device), g1, ind[1].to(g1.device), cam, th.tau_mask,
                                          backend=backend, culling=pcfg.culling)
        if progress is not None:
            progress("masks", i + 1, len(eval_cams))
    t3 = time.time()
    seconds = dict(ev.seconds)
    seconds.update({"evidence_total": t1 - t0, "gating": t2 - t1, "masks": t3 - t2})
    return DiffResult(ev, th, changed, geometric, d.decisions, masks, seconds,
                      instance_paths=[dict(p[1], model=name) for p, name in zip(picked, ("before", "after"))],
                      gating_ids=ids, changes=d.changes, change_ids=d.change_ids, dropped=d.dropped,
                      occupancy=[dict(model_occupancy(m, i, g.opacity(), th), model=name)
                                 for m, i, g, name in zip(ev.models, ids, (g0, g1), ("before", "after"))])
