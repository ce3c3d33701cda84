"""``changes.json``: one entry per physical change, in the capture's world frame.

Gating (``gating.py``) decides per *instance of one model*: a moved object is a changed instance of the before
model (at its old place) and one of the after model (at its new place); a repainted object is seen by both models at
the same place. This module groups those decisions into physical changes:

1. **Fragments.** A changed instance with fewer than ``min_primitives`` Gaussians is a fragment. It is merged into a
   change of the same model whose box (enlarged by ``merge_margin`` of its diagonal) holds the fragment's centre;
   otherwise it is dropped: its Gaussians are unmarked, so masks, overlays, the PLY and ``changes.json`` agree, and
   ``changes.json["dropped_fragments"]`` lists it. ``min_primitives=0`` keeps every instance.
2. **Same place.** A before and an after instance whose boxes overlap (3D IoU >= ``same_place_iou``) are one
   change seen by both models (``kind`` "appearance" for a repaint, "geometric" for a change of shape in place).
3. **Moves.** A before-only instance (gone from its place) and an after-only instance (new at its place) of the
   same size -- every sorted box extent within ``move_extent_ratio`` and primitive counts within
   ``move_count_ratio``; when either was gated appearance, also mean colours within ``move_colour_distance`` -- are
   one moved object (``kind`` "moved", with ``before`` and ``after`` boxes and the
   ``displacement`` of the box centres). Pairs are taken greedily by colour difference (mean SH-DC colour).
4. The rest: "removed" (before only, geometric), "added" (after only, geometric), "appearance" (one model only).

A move paired across classes (one side gated appearance) is geometric: that side's Gaussians are made geometric
in every output (:func:`geometric_ids`; the entry's ``reclassified`` names the side).

Boxes are axis-aligned boxes of the Gaussians' centres, transformed from the model frame back to the world frame of
the capture's ``transforms.json`` (the pair's shared frame; the inverse of the dataparser's
``x_model = s (R x + t)``): their units are those of the capture's camera poses (metres for a metric capture).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch

from ..render import Gaussians
from .gating import dc_rgb, models_gap


@dataclass
class GroupingConfig:
    """How instance decisions become physical changes (``changes.json``)."""

    min_primitives: int = 32
    """Changed instances with fewer Gaussians are fragments: merged into an enclosing change of the same model, else
    dropped (unmarked everywhere and listed in changes.json 'dropped_fragments'). 0 keeps every instance."""
    merge_margin: float = 0.1
    """A fragment merges into a change whose box, enlarged by this fraction of its diagonal, holds its centre."""
    same_place_iou: float = 0.25
    """A before and an after instance with boxes of at least this 3D IoU are one change seen by both models."""
    move_extent_ratio: float = 0.6
    """A removed and an added instance are one moved object when each sorted box extent ratio is at least this."""
    move_count_ratio: float = 0.4
    """... and the ratio of their primitive counts is at least this."""
    move_colour_distance: float = 0.1
    """When either of the two was classified appearance (one model only), their mean colours (RGB in [0,1]) must
    also be this close: the same object, seen gone in one place and new in another."""


def world_from_model(record: Mapping[str, Any]) -> Tuple[np.ndarray, np.ndarray, float]:
    """(R [3,3], t [3], s) of the dataparser's normalisation ``x_model = s (R x + t)`` from a world-frame record."""
    T = np.asarray(record.get("transform", np.eye(4)[:3]), dtype=np.float64)
    return T[:3, :3], T[:3, 3], float(record.get("scale", 1.0))


def to_world(points: np.ndarray, record: Mapping[str, Any]) -> np.ndarray:
    """Model-frame points [N,3] -> world frame of the capture's transforms.json: ``x = R^T (x_model / s - t)``."""
    R, t, s = world_from_model(record)
    return (np.asarray(points, dtype=np.float64) / s - t) @ R


def box_of(p: np.ndarray) -> Dict[str, List[float]]:
    """Axis-aligned box of points [N,3]: min, max, center, size (as changes.json gives each change)."""
    lo, hi = p.min(0), p.max(0)
    return {"min": lo.tolist(), "max": hi.tolist(), "center": ((lo + hi) / 2).tolist(), "size": (hi - lo).tolist()}


def _iou3d(a: Mapping[str, Sequence[float]], b: Mapping[str, Sequence[float]]) -> float:
    lo = np.maximum(a["min"], b["min"])
    hi = np.minimum(a["max"], b["max"])
    inter = float(np.prod(np.clip(hi - lo, 0, None)))
    va = float(np.prod(np.asarray(a["max"]) - np.asarray(a["min"])))
    vb = float(np.prod(np.asarray(b["max"]) - np.asarray(b["min"])))
    return inter / max(va + vb - inter, 1e-12)


def _inside(p: Sequence[float], box: Mapping[str, Sequence[float]], margin: float) -> bool:
    lo, hi = np.asarray(box["min"]), np.asarray(box["max"])
    pad = margin * float(np.linalg.norm(hi - lo))
    return bool(np.all(np.asarray(p) >= lo - pad) and np.all(np.asarray(p) <= hi + pad))


@dataclass(eq=False)
class _Inst:  # one changed instance of one model
    model: int
    instance: int
    cls: str
    sel: np.ndarray  # [N_t] bool
    box: Dict[str, List[float]]
    colour: np.ndarray
    decision: Any


@dataclass
class ModelGeometry:
    """What the gating and grouping read from each model, computed once per pair (threshold searches group many
    times): world-frame centres, mean SH-DC colour per Gaussian, the instance ids the decisions refer to, and each
    Gaussian's distance to the other model and its nearest counted Gaussian there's colour (``gating.models_gap``,
    for the vacancy and the shading tests)."""

    world: Tuple[np.ndarray, np.ndarray]
    rgb: Tuple[np.ndarray, np.ndarray]
    ids: Tuple[np.ndarray, np.ndarray]
    gap: Optional[Tuple[np.ndarray, np.ndarray]] = None
    partner_rgb: Optional[Tuple[np.ndarray, np.ndarray]] = None
    """Per model [N_t,3]: the ``rgb`` of each Gaussian's nearest counted Gaussian of the other model (the gap's
    neighbour; NaN where there is none), for the shading test (``gating.shading_ratio``)."""
    partner_index: Optional[Tuple[np.ndarray, np.ndarray]] = None
    """Per model [N_t]: the index of that nearest counted Gaussian in the other model (-1 where there is none), for
    the mutual test (``detect.decide``)."""

    @classmethod
    def of(cls, g0: Gaussians, g1: Gaussians, record: Mapping[str, Any]) -> "ModelGeometry":
        models = (g0, g1)
        world = tuple(to_world(g.means.detach().cpu().numpy(), record) for g in models)
        rgb = tuple(dc_rgb(g) for g in models)
        gap, index = models_gap(models, return_index=True)  # in the model frame both share (check_one_frame)
        partner = []
        for t in (0, 1):
            p = np.full((len(index[t]), 3), np.nan)
            p[index[t] >= 0] = rgb[1 - t][index[t][index[t] >= 0]]
            partner.append(p)
        return cls(world, rgb,  # type: ignore[arg-type]
                   tuple(g.instance_ids.detach().cpu().numpy() if g.instance_ids is not None  # type: ignore
                         else np.full(len(g), -1) for g in models), gap, (partner[0], partner[1]),
                   (np.asarray(index[0]), np.asarray(index[1])))

    def shade(self, t: int) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """``gating.gate_model``'s ``shade_rgb`` for model t: (its colours, its partners' colours), or None."""
        return None if self.partner_rgb is None else (self.rgb[t], self.partner_rgb[t])


def group_changes(decisions: Sequence[Any], g0: Optional[Gaussians], g1: Optional[Gaussians],
                  record: Optional[Mapping[str, Any]], cfg: Optional[GroupingConfig] = None,
                  tau_wgeo: Optional[float] = None, geometry: Optional[ModelGeometry] = None,
                  tau_vac: Optional[float] = None
                  ) -> Tuple[List[Dict[str, Any]], Tuple[np.ndarray, np.ndarray], List[Dict[str, Any]]]:
    """Physical changes from the gating decisions (module docstring).

    A change seen in the same place by both models whose two sides were gated differently (one geometric, one
    appearance) is classified once, from both sides (ours): geometric when their pooled vacancy (opacity-free:
    weighted by primitive counts) reaches ``tau_vac``, appearance otherwise. The two models' PlenoCI evidence has
    disagreed there, and the vacancy sees the whole object in both: a repaint leaves every Gaussian a counterpart,
    a geometric change does not. (Until 2026-12-17 the mean w_geo over both sides' PlenoCI rays decided first; on
    the box pair of tests/test_change_e2e.py the repainted box then came out geometric after a renderer change
    moved its before side's mean w_geo to 0.55 (after side 0.38), with vacancy 0.00 on both sides.)
    ``tau_vac=None`` pools the mean w_geo against ``tau_wgeo`` instead; ``tau_wgeo=None`` keeps "geometric if
    either side is" (both sides are then made geometric in every output).

    ``geometry`` (:meth:`ModelGeometry.of`) replaces ``g0, g1, record`` when the grouping runs many times.

    Returns ``(changes, (id0, id1), dropped)``: the ``changes.json`` entries (``id`` 0..K-1), the change id of each
    Gaussian of the before / after model (``[N_t]`` int64, -1 = unchanged or dropped), and the dropped fragments.
    """
    cfg = cfg or GroupingConfig()
    geo_ = geometry if geometry is not None else ModelGeometry.of(g0, g1, record)  # type: ignore[arg-type]
    world, rgb, ids = geo_.world, geo_.rgb, geo_.ids
    insts: List[_Inst] = []
    for d in decisions:
        if not d.changed:
            continue
        sel = ids[d.model] == d.instance
        if not sel.any():
            continue
        insts.append(_Inst(d.model, int(d.instance), d.cls, sel, box_of(world[d.model][sel]),
                           rgb[d.model][sel].mean(0), d))
    # 1. fragments
    big = [i for i in insts if i.sel.sum() >= cfg.min_primitives]
    dropped: List[Dict[str, Any]] = []
    merged_into: Dict[int, List[_Inst]] = {id(i): [] for i in big}
    for f in insts:
        if f.sel.sum() >= cfg.min_primitives:
            continue
        host = next((b for b in sorted(big, key=lambda b: -int(b.sel.sum()))
                     if b.model == f.model and _inside(f.box["center"], b.box, cfg.merge_margin)), None)
        if host is None:
            dropped.append({"model": ("before", "after")[f.model], "instance": f.instance, "class": f.cls,
                            "n_primitives": int(f.sel.sum()), "box": f.box, "score": float(f.decision.score)})
        else:
            merged_into[id(host)].append(f)
    # 2. same place, 3. moves
    before = [i for i in big if i.model == 0]
    after = [i for i in big if i.model == 1]
    groups: List[Tuple[str, Optional[_Inst], Optional[_Inst]]] = []
    used_a: set = set()
    for b in before:
        best = max(((a, _iou3d(b.box, a.box)) for a in after if id(a) not in used_a), key=lambda x: x[1],
                   default=(None, 0.0))
        if best[0] is not None and best[1] >= cfg.same_place_iou:
            used_a.add(id(best[0]))
            a = best[0]
            geo = "geometric" in (b.cls, a.cls)
            if geo and b.cls != a.cls and tau_wgeo is not None:  # the two sides disagree: pool their evidence
                if tau_vac is not None:  # the vacancy decides (docstring)
                    nb, na = b.decision.n_primitives, a.decision.n_primitives
                    geo = (nb * b.decision.vacancy + na * a.decision.vacancy) / max(nb + na, 1) >= tau_vac
                else:
                    n_pl = b.decision.n_plenoci_rays + a.decision.n_plenoci_rays
                    geo = (b.decision.geo_mass + a.decision.geo_mass) / max(n_pl, 1) >= tau_wgeo
            groups.append(("geometric" if geo else "appearance", b, a))
        else:
            groups.append(("", b, None))
    left_b = [gi for gi, g in enumerate(groups) if g[0] == ""]
    left_a = [a for a in after if id(a) not in used_a]
    cands = []
    for gi in left_b:
        b = groups[gi][1]
        for a in left_a:
            eb, ea = np.sort(b.box["size"]), np.sort(a.box["size"])
            ext = float(np.min(np.minimum(eb, ea) / np.maximum(np.maximum(eb, ea), 1e-12)))
            nb, na = int(b.sel.sum()), int(a.sel.sum())
            col = float(np.linalg.norm(b.colour - a.colour))
            same_colour = col <= cfg.move_colour_distance or b.cls == a.cls == "geometric"
            if ext >= cfg.move_extent_ratio and min(nb, na) / max(nb, na) >= cfg.move_count_ratio and same_colour:
                cands.append((col, gi, a))
    paired_b: set = set()
    for _, gi, a in sorted(cands, key=lambda c: c[0]):
        if gi in paired_b or id(a) in used_a:
            continue
        paired_b.add(gi)
        used_a.add(id(a))
        groups[gi] = ("moved", groups[gi][1], a)
    groups = [(k or ("removed" if b.cls == "geometric" else "appearance"), b, a) for k, b, a in groups]
    groups += [("added" if a.cls == "geometric" else "appearance", None, a) for a in after if id(a) not in used_a]

    change_id = [np.full(len(i), -1, dtype=np.int64) for i in ids]
    frame = {"frame": "world frame of the capture's transforms.json (the pair's shared frame)",
             "units": "units of the capture's camera poses (metres for a metric capture)",
             "box": "axis-aligned box of the Gaussians' centres"}
    out: List[Dict[str, Any]] = []
    for k, (kind, b, a) in enumerate(groups):
        e: Dict[str, Any] = {"id": k, "kind": kind,
                             "class": "geometric" if kind in ("moved", "removed", "added", "geometric") else "appearance",
                             "seen_by": [n for n, x in (("before", b), ("after", a)) if x is not None]}
        for name, inst in (("before", b), ("after", a)):
            if inst is None:
                continue
            sel = inst.sel.copy()
            for f in merged_into[id(inst)]:
                sel |= f.sel
            change_id[inst.model][sel] = k
            d = inst.decision
            e[name] = {"instance": inst.instance, "merged_fragments": [f.instance for f in merged_into[id(inst)]],
                       "n_primitives": int(sel.sum()), "box": box_of(world[inst.model][sel]),
                       "mean_colour_rgb": inst.colour.round(4).tolist(), "instance_class": inst.cls,
                       "score": float(d.score), "anchor_fraction": float(d.psi), "geo_score": float(d.geo_score),
                       "mean_w_geo": float(d.mean_wgeo), "geo_mass": float(d.geo_mass),
                       "vacancy": float(d.vacancy)}
        if kind == "moved":
            e["reclassified"] = [n for n, x in (("before", b), ("after", a)) if x.cls == "appearance"]
        if b is not None and a is not None:
            e["displacement"] = (np.asarray(e["after"]["box"]["center"]) - np.asarray(e["before"]["box"]["center"])
                                 ).tolist()
            e["distance"] = float(np.linalg.norm(e["displacement"]))
        e.update(frame)
        out.append(e)
    return out, (change_id[0], change_id[1]), dropped


def appearance_ids(changes: Sequence[Mapping[str, Any]]) -> List[int]:
    """Ids of the changes whose class is appearance although a side was gated geometric (the pooled decision of
    a same-place change): their Gaussians are appearance in every output."""
    return [c["id"] for c in changes if c["class"] == "appearance"
            and any(c.get(s, {}).get("instance_class") == "geometric" for s in ("before", "after"))]


def geometric_ids(changes: Sequence[Mapping[str, Any]]) -> List[int]:
    """Ids of the changes whose class is geometric although a side was gated appearance (a move paired across
    classes): their Gaussians are geometric in every output, so masks, PLY and changes.json agree."""
    return [c["id"] for c in changes if c["class"] == "geometric"
            and any(c.get(s, {}).get("instance_class") == "appearance" for s in ("before", "after"))]
