"""From per-primitive evidence to changed instances (paper sec. 4.1) and geometric instances (sec. 4.2).

The paper leaves the anchor and occupancy definitions open; here they are, exactly:

- Anchors ``A_t`` (the sparse set ``Delta G'_t``): the primitives of model t into which at least one edge ray was
  pooled. Each anchor carries its mean ray change ``dbar_i = delta_sum_i / count_i``.
- Instance score ``s_m = mean_{i in A_t^m} dbar_i`` (mean over the instance's anchors, each anchor weighing the
  same, as "mean delta over Delta G'^m_t"), compared with ``tau_inst``.
- Occupancy ``psi_m = |A_t^m| / |G_t^m|``: the fraction of the instance's primitives that are anchors, compared
  with ``tau_anc``. Edge rays only reach primitives along image edges, so psi measures how much of the instance
  the evidence actually covers: a few stray anchors on a large instance (a wall, the floor) have a small psi and
  cannot flip the whole instance, while a changed object seen along its outline in many views keeps a high one.
  |G_t^m| counts the primitives with opacity >= ``min_opacity`` (near-transparent ones never receive rays).
- Two switchable departures of the score (ours; ``score_prior = score_relative = 0`` is the paper's plain mean):
  ``s_m = (sum_{i in A^m} dbar_i + k mu_t) / (|A^m| + k) - r mu_t`` with ``k = score_prior``, ``r =
  score_relative`` and ``mu_t`` the model's typical anchor change (the median of dbar over all its anchors).
  The prior (k pseudo-anchors at mu_t) pulls the score of an instance seen by few anchors towards the scene's
  level: a 10-Gaussian fragment with 3 noisy anchors no longer outscores a 100-Gaussian object with 60 changed
  ones. The relative form measures an instance against the pair's own nuisance level: exposure, relighting and
  different trajectories raise every ray's delta (on the suite's calib split mu_t was 0.02-0.05 on plain pairs,
  0.07-0.10 on the relit and exposure + trajectory ones), so an absolute tau_inst is either too low there or too
  high elsewhere. The reference is the median over all of the model's anchors, so it assumes that most of the
  scene's edges did not change: a change that covers more than half of them (a whole room repainted) sets the
  reference to its own level and is not detected in the relative form (``score_relative = 0`` then).
- A third switchable departure, the noise-scaled threshold (ours, 2026-12-23; ``tau_snr = 0`` is off): an
  instance is changed when ``s_m >= min(tau_inst, tau_snr sigma_t)`` (and psi passes), with ``sigma_t`` the robust
  spread of the model's anchor changes, 1.4826 x the median absolute deviation of dbar from mu_t
  (:func:`anchor_noise`). ``s_m`` is already measured from mu_t, so ``s_m / sigma_t`` is how many noise units an
  instance stands above the scene. A fixed tau_inst serves the noisy pairs (relighting, exposure: sigma_t 0.017-0.04
  on the suite's calib split, where tau_inst is the binding gate) but is too high on plain pairs, where sigma_t is
  0.008-0.012 and a small retextured object (a few dozen anchors, mean change 0.11 against mu_t 0.011) scores 0.085:
  noise units put its threshold at tau_snr sigma_t instead. tau_inst stays the ceiling, so no pair gets a higher
  threshold than before.
- A fourth switchable departure, the changed-anchor fraction (ours, 2026-12-23; ``tau_phi = 0`` is off):
  ``phi_m`` is the share of the instance's anchors whose own change stands above the score's reference
  ``r mu_t`` (``score_relative`` r: mu_t in the preset's relative form, 0 in the paper's absolute one) by more than
  ``min(phi_level, phi_sigmas sigma_t)`` (noise units, capped by an absolute level as the score's threshold is with
  tau_snr), and a changed instance needs ``phi_m >= tau_phi``. The cap matters where the changes are a large share
  of the scene's anchors: there mu_t and sigma_t measure the changes, not the noise (the box demo: mu_t 0.21, sigma_t
  0.20), and noise units alone put the level out of reach of every changed anchor. The score is a
  mean, so an instance whose surface changed only in part -- a transparent or mirror-like object showing a moved or
  removed neighbour, a surface under a new shadow -- reaches tau_inst from a minority of strongly changed anchors,
  while a repainted, moved, added or removed object changes along all of its outline. On the suite's calib split
  (superpoint-8 models) the flagged instances that the ground truth calls unchanged had phi 0.05-0.47 on the
  transparent sphere and its neighbours of calib_14 and the walls of calib_23, the changed objects mostly >= 0.88.
- A fifth switchable departure, a second tier for coherent instances (ours, 2026-12-24; ``tau_inst_low = 0`` is
  off): an instance that fails ``tau_inst`` is still changed when ``s_m >= tau_inst_low``, psi passes and
  ``phi_m >= tau_phi_high``, i.e. nearly every one of its anchors changed on its own. A small object whose texture
  changed has few anchors, so the score's prior (k pseudo-anchors at mu_t) pulls its mean towards the scene's, and
  it scores just under tau_inst (0.074-0.087 against 0.10, phi 0.95-0.97: the test split's retextured sphere, seen
  in a diagnosis); the instances a lower tau_inst lets through beside real changes (shadows, reflections, walls)
  change on a minority of their anchors.
- A sixth switchable departure, the shading test (ours, 2026-12-24; ``tau_shade = 0`` is off): a changed instance
  whose colour change one brightness factor explains is a change of light, not of the scene, and is not marked
  changed. Each of its counted Gaussians' view-independent colour c_i (SH degree 0, :func:`dc_rgb`) is compared with
  that of its partner p_i, the nearest counted Gaussian of the other model (the vacancy test's neighbour); with the
  least-squares gain ``g_m = sum c.p / sum p.p`` -- one for the three channels --
  ``q_m = sum |c_i - g_m p_i|_1 / sum |c_i - p_i|_1`` (:func:`shading_ratio`) is the share of the change that the
  gain leaves unexplained, and ``q_m < tau_shade`` with vacancy ``v_m < tau_vac`` (the other model has a surface
  there) unmarks it. A shadow that moved over a patch of floor scales the patch's colours and keeps their
  chromaticity and pattern (q 0.22-0.41 on the calib split's relit false alarms); a repaint changes the
  chromaticity, a retexture the pattern, so no single gain maps one onto the other (q 0.80-1.02 on the calib
  repaints and retextures; 0.57-1.08 on moved, added and removed objects, whose partners are other surfaces). What it
  cannot see: a repaint that only darkens or lightens an object (grey to dark grey) looks like shade, and is missed.
  The preset's 0.6 came from two rules written before their data were scored (0.5 on five calib sets, then 0.6 on a
  calib set rendered after its rule; BENCHMARKS.md "The shading test"). The lowest q of a true change that the
  vacancy does not exempt was 0.63 there, so the margin is thin.
- A seventh switchable departure, the colour test (ours, 2026-12-24; ``tau_colour = 0`` is off): a changed instance
  whose Gaussians kept their colours is not a change. With the shading test's partners p_i,
  ``c_m = D_m / D_t`` (:func:`colour_ratio`), where ``D_m`` is the mean of ``|c_i - p_i|_1`` over the instance's
  counted Gaussians and ``D_t`` the same mean over every counted Gaussian of its model: two independent
  optimisations never agree exactly (texture misregistration, noise, exposure), so a Gaussian's difference is
  measured against the pair's own typical difference. ``c_m < tau_colour`` with vacancy ``v_m < tau_vac`` unmarks the
  instance. The rays that reached such an instance changed while its own colours and place did not: a fragment of a
  wall or floor beside a moved object, or one that the two models reconstruct differently along its edges (on the
  calib sets, the flagged instances the truth calls unchanged had c_m 0.82-2.36, six of fifteen under 1.2;
  flagged true changes without the vacancy exemption c_m >= 1.29, since a repaint or retexture changes its
  Gaussians' colours and a moved object's neighbours are other surfaces). What it cannot see: a change that the
  models do not resolve in colour -- a retexture whose new pattern averages to the old colours at the model's
  resolution -- looks unchanged, and so does an object moved by less than its Gaussians' own size (vacancy_radius
  sigmas), whose partners are then its own old Gaussians. The preset's 1.2 was fixed from the fit data before its confirmation data were scored
  (BENCHMARKS.md "The colour test").
- Changed primitives ``Delta G^all_t``: every primitive of a changed instance. An eighth switchable departure, the
  per-Gaussian trim (ours, 2026-12-25; ``trim_colour = 0`` is off, the preset's 0.4 on; applied by ``detect.decide`` after
  the grouping), marks instances in part. A counted Gaussian of a changed instance whose partner lies within
  ``vacancy_radius`` of its own sigmas, and whose colour differs from the partner's by less than ``trim_colour`` x
  D_t (the colour test's mean, :func:`kept_gaussians`), kept its place and colour, and is not marked. The aim is a
  support surface only partly under a moved, added or removed object, whose part beside the object kept its
  colours. Vacant Gaussians (the object itself, the surface it uncovered) and recoloured ones (a repaint, a
  retexture) stay marked. ``grid.PairData`` and the diff's per-scene ``--grid-search`` render the trimmed
  Gaussians without an instance channel (``grid.scoring_models``), which makes their scores exact for partial marks
  (a first fit without that was wrong by up to 0.05 on a pair, and its adoption was reverted). The preset's 0.4 was
  fixed from an exact calib fit (85 change pairs, 0.8404 -> 0.8468, no set losing) before its confirmation data
  were looked at; on the test split, scored after the decision, it lost 0.005 (CPU) and 0.011 (GPU) (BENCHMARKS.md
  "The per-Gaussian trim scored exactly").
- A ninth switchable departure, the mutual test (ours, 2026-12-25; ``tau_mutual = 0`` is off, as in the preset: it
  failed its rule): a repaint or a retexture changes what both captures see, so both models mark it.
  After both models are gated, a changed instance that is not vacant (``v_m < tau_vac``: the other model has a
  surface where it is) and scores under ``mutual_score`` is unmarked when fewer than ``tau_mutual`` of its counted
  Gaussians have a partner (their nearest counted Gaussian of the other model, the vacancy test's neighbour) that
  the other model marks (``detect.decide``; the share is ``InstanceDecision.mutual``, computed from the gates above
  and before this test, so the order of the two models does not matter). A stage diagnosis of 198 calib pairs
  (BENCHMARKS.md "Screen MU") found the largest false alarms on change pairs, unchanged transparent objects under
  relighting or another trajectory, marked in one model only: the marked non-vacant instances that the truth calls
  unchanged had a median share of 0.14, the true changes 0.92. What it cannot see: a real change that one model
  fails to mark (a small object, an instance split differently) is lost unless it scores at least mutual_score. The
  exact calib fit (22 sets, 139 change pairs) lost: 0.8542 off, 0.8519 at its best (0.05, 0.15), because a small
  retexture that one model alone marks (seed-2026 calib_16) was lost (0.994 -> 0), while the transparent sphere's
  false alarm went (seed-2026 GPU calib_14_remove 0.108 -> 0.667; BENCHMARKS.md "Candidate MU").
- Geometric (sec. 4.2): over PlenoCI rays, ``dgeo_i = sum w_geo delta / sum w_geo``; geometric anchors are the
  primitives with ``sum w_geo > 0``; an instance is geometric when it is already changed, the mean of dgeo over its
  geometric anchors >= ``tau_inst_geo``, their occupancy >= ``tau_anc_geo`` and its mass ``sum w_geo >= tau_geo``
  (= 1). ``Delta G^app_t = Delta G^all_t \\ Delta G^geo_t``.
- The paper gates both occupancies with one ``tau_anc`` (sec. 4.2: "and anchor fraction psi >= tau_anc"); here the
  geometric one has its own ``tau_anc_geo`` (set it equal to ``tau_anc`` for the paper's rule). PlenoCI rays are a
  subset of the edge rays (those with lambda2 evidence), so the geometric occupancy of an object is systematically
  lower than its detection occupancy: on the suite's calib split the changed objects' psi was 0.24-0.70 while a
  moved box's geometric psi is 0.17 (tests/test_change_core.py), so a tau_anc high enough to reject the false
  alarms (unchanged instances with a few high-delta anchors, psi 0.04-0.3) would also make every move appearance.
- Added here (set ``tau_wgeo = 0`` for the paper's rule): the mean of w_geo over the PlenoCI rays pooled into the
  instance must reach ``tau_wgeo``. The weighted mean dgeo cancels the weights' scale, and the mass is an absolute
  ray count that grows with resolution and the number of views, so neither separates a recoloured object (its
  occlusion edges stay where they were: both models' e agree, w_geo is small on most of its PlenoCI rays, but the
  colour change makes every delta large) from a moved one (w_geo near 1 along its old and new outlines). The mean
  w_geo is that fraction directly and does not depend on resolution or view count.
- Added here too (set ``tau_vac > 1`` for the paper's rule): a changed instance is also geometric when the other
  model has no surface where its Gaussians are. Its *vacancy* ``v_m`` is the opacity-weighted fraction of its
  counted Gaussians whose nearest counted Gaussian of the other model is farther than ``vacancy_radius`` times its
  own largest standard deviation (:func:`counterpart_gap`, which says why that unit); ``v_m >= tau_vac`` makes it geometric whatever its PlenoCI evidence. An added, removed or moved object leaves the other model empty where it is
  (calib split, CPU models: v = 0.34-0.95 on the detected geometric changes), a repaint or retexture does not
  (v = 0.00 on both sides of the repainted panel), because two independent optimisations place their Gaussians on
  the same surfaces even when not at the same points. It answers the classification misses the suite's test split
  showed, where an added cylinder's and a removed box's mean w_geo (0.49, 0.28) fell short of tau_wgeo: PlenoCI
  sees only an object's outline, the vacancy sees all of it. A flat object added on a table stays appearance by
  this test (its Gaussians lie within their own extent of the table's): at the CPU models' scale it is one.
Primitives without an instance (id < 0) are never marked.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
import yaml
from torch import Tensor

from ..resources import data_dir
from .evidence import ModelEvidence


PRESET_PATH = data_dir("configs") / "change.yaml"
"""The global preset: the only place its values are written (``Thresholds`` reads its defaults from it)."""


def read_preset_yaml(path: Path) -> dict:
    """A threshold preset file as a mapping (thresholds:, instance_check:, plenoci:, provenance:); clear errors for
    a missing file, bad YAML or a non-mapping. The one reader of preset files."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: threshold preset not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from e
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a threshold preset is a YAML mapping with 'thresholds:' (see configs/change.yaml)")
    return data


def _read_preset(path: Path = PRESET_PATH) -> Dict[str, float]:
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the global threshold preset is missing (it ships in configs/; restore it "
                                "with git, or write one with ns-plenoci-calibrate)")
    data = read_preset_yaml(path).get("thresholds")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: no 'thresholds:' mapping")
    return data


_PRESET = _read_preset()
_FIELDS = ("tau_inst", "tau_inst_geo", "tau_anc", "tau_anc_geo", "tau_geo", "tau_wgeo", "tau_vac", "vacancy_radius",
           "tau_mask", "min_opacity", "score_prior", "score_relative", "tau_snr", "tau_phi", "phi_sigmas", "phi_level",
           "anchor_fraction_ref", "tau_inst_low", "tau_phi_high", "tau_shade", "tau_colour", "trim_colour",
           "tau_mutual", "mutual_score")
_missing = [k for k in _FIELDS if k not in _PRESET]
if _missing:
    raise ValueError(f"{PRESET_PATH}: thresholds {_missing} missing; every one of {list(_FIELDS)} must be given")


@dataclass
class Thresholds:
    """Instance gating thresholds (sec. 4.1-4.2). Defaults: the global preset ``configs/change.yaml`` (read at
    import; its provenance is written there)."""

    tau_inst: float = float(_PRESET["tau_inst"])
    """Mean per-anchor change an instance needs to be marked changed."""
    tau_inst_geo: float = float(_PRESET["tau_inst_geo"])
    """Mean PlenoCI-weighted change an instance needs to be marked geometric."""
    tau_anc: float = float(_PRESET["tau_anc"])
    """Occupancy gate psi: minimum fraction of an instance's primitives that are anchors."""
    tau_anc_geo: float = float(_PRESET["tau_anc_geo"])
    """Occupancy gate of the geometric anchors (sec. 4.2; the paper reuses tau_anc: set them equal for its rule)."""
    tau_geo: float = float(_PRESET["tau_geo"])
    """Minimum geometric mass sum w_geo over the instance (the paper's tau_geo = 1)."""
    tau_wgeo: float = float(_PRESET["tau_wgeo"])
    """Mean w_geo over the instance's PlenoCI rays needed for geometric (our addition; 0 = the paper's rule)."""
    tau_vac: float = float(_PRESET["tau_vac"])
    """A changed instance with vacancy >= tau_vac is geometric (our addition, module docstring; > 1 = the paper's
    rule)."""
    vacancy_radius: float = float(_PRESET["vacancy_radius"])
    """A Gaussian is vacant when the other model's nearest Gaussian is farther than this many of its own largest
    standard deviations (:func:`counterpart_gap`)."""
    tau_mask: float = float(_PRESET["tau_mask"])
    """Rendered change masks are thresholded at this value (the paper's 0.5)."""
    min_opacity: float = float(_PRESET["min_opacity"])
    """Primitives below this opacity do not count in |G^m| for psi."""
    score_prior: float = float(_PRESET["score_prior"])
    """k pseudo-anchors at the model's typical anchor change mu_t in the instance score (ours, module docstring;
    0 = the paper's plain mean over anchors)."""
    score_relative: float = float(_PRESET["score_relative"])
    """r: the instance score minus r mu_t, i.e. measured against the pair's own nuisance level (ours, module
    docstring; 0 = the paper's absolute score, 1 = relative)."""
    tau_snr: float = float(_PRESET["tau_snr"])
    """Noise-scaled threshold: an instance is changed from ``score >= min(tau_inst, tau_snr * sigma_t)``, sigma_t the
    robust spread of the model's anchor changes (:func:`anchor_noise`; ours, module docstring; 0 = off, tau_inst
    alone as the paper)."""
    tau_phi: float = float(_PRESET["tau_phi"])
    """Minimum changed-anchor fraction phi_m of a changed instance (ours, module docstring; 0 = off, the paper)."""
    phi_sigmas: float = float(_PRESET["phi_sigmas"])
    """An anchor counts as changed in phi_m when its dbar exceeds the score's reference r mu_t by more than
    min(phi_level, phi_sigmas sigma_t)."""
    phi_level: float = float(_PRESET["phi_level"])
    """The cap of that level (an absolute change; module docstring)."""
    anchor_fraction_ref: float = float(_PRESET["anchor_fraction_ref"])
    """f_ref: on a model whose anchor fraction f_t (anchors / counted primitives) is below this, both occupancy gates
    scale with it: tau_anc f_t / f_ref and tau_anc_geo f_t / f_ref (:func:`occupancy_scale`; ours, module docstring;
    0 = off, the paper's fixed tau_anc)."""

    tau_inst_low: float = float(_PRESET["tau_inst_low"])
    """Second tier (ours, module docstring; 0 = off): an instance under tau_inst is changed when its score reaches
    tau_inst_low, psi passes and phi_m >= tau_phi_high."""
    tau_phi_high: float = float(_PRESET["tau_phi_high"])
    """The changed-anchor fraction the second tier asks for (read only when tau_inst_low > 0)."""
    tau_shade: float = float(_PRESET["tau_shade"])
    """Shading test (ours, module docstring; 0 = off, the paper): a changed instance whose colour change one
    brightness factor explains -- q_m < tau_shade (:func:`shading_ratio`) -- and whose vacancy is under tau_vac is a
    change of light (a shadow), not of the scene, and is not marked changed."""
    tau_colour: float = float(_PRESET["tau_colour"])
    """Colour test (ours, module docstring; 0 = off, the paper): a changed instance whose Gaussians differ from their
    partners in the other model by less than tau_colour times the pair's typical difference -- c_m < tau_colour
    (:func:`colour_ratio`) -- and whose vacancy is under tau_vac kept its colour and its place, and is not marked
    changed."""
    trim_colour: float = float(_PRESET["trim_colour"])
    """Per-Gaussian trim (ours; 0 = off, the paper marks every Gaussian of a changed instance): a Gaussian of a
    changed instance that has a partner within vacancy_radius of its sigmas and differs from it by less than
    trim_colour times the pair's typical difference (:func:`kept_gaussians`) is not marked."""

    tau_mutual: float = float(_PRESET["tau_mutual"])
    """Mutual test (ours, module docstring; 0 = off, the paper): a changed instance that is not vacant and scores
    under mutual_score is unmarked when fewer than tau_mutual of its counted Gaussians have a partner in the other
    model that is marked changed (``detect.decide``)."""
    mutual_score: float = float(_PRESET["mutual_score"])
    """The score from which the mutual test no longer applies (read only when tau_mutual > 0)."""

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


SWITCHES_OFF = {"tau_snr": 0.0, "tau_phi": 0.0, "anchor_fraction_ref": 0.0, "tau_inst_low": 0.0, "tau_shade": 0.0,
                "tau_colour": 0.0, "trim_colour": 0.0, "tau_mutual": 0.0}
"""The values that turn the gates added since 2026-12-23 off (the paper's rule). A diff report written before they
existed lacks their keys and ran without them: :func:`thresholds_of_report` reads it so."""


def thresholds_of_report(recorded: Dict[str, float]) -> "Thresholds":
    """The thresholds a diff ran with, from its report.json ``thresholds`` mapping: keys an older report lacks are
    the switches of :data:`SWITCHES_OFF` (off, as that diff ran), not today's preset."""
    return Thresholds(**{**SWITCHES_OFF, **recorded})


@dataclass
class InstanceDecision:
    model: int
    instance: int
    n_primitives: int
    n_anchors: int
    score: float
    psi: float
    changed: bool
    geo_score: float
    geo_psi: float
    geo_mass: float
    mean_wgeo: float
    n_plenoci_rays: int
    geometric: bool
    vacancy: float = 0.0
    noise: float = 0.0
    """sigma_t of the instance's model (:func:`anchor_noise`), which the noise-scaled threshold reads."""
    phi: float = 1.0
    """Changed-anchor fraction phi_m (module docstring): share of the anchors more than min(phi_level, phi_sigmas
    sigma_t) above r mu_t."""
    occupancy: float = 1.0
    """The factor on tau_anc and tau_anc_geo of the instance's model (:func:`occupancy_scale`; 1 = the fixed gates)."""
    shading: float = 1.0
    """q_m of the shading test (:func:`shading_ratio`): the share of its colour change that one brightness factor
    leaves unexplained (1 when not computed)."""
    colour: Optional[float] = None
    """c_m of the colour test (:func:`colour_ratio`): its Gaussians' mean colour difference to their partners over
    the model's mean (None when not computed)."""
    mutual: Optional[float] = None
    """The mutual test's share (module docstring): of its counted Gaussians, those whose partner the other model marks
    changed (None when not computed: the test off, or the instance not marked by the gates)."""

    def unmarked_by_mutual(self, th: "Thresholds") -> bool:
        """Does the mutual test (module docstring) unmark this instance?"""
        return th.tau_mutual > 0 and self.mutual is not None and self.mutual < th.tau_mutual and \
            self.score < th.mutual_score and self.vacancy < th.tau_vac

    @property
    def cls(self) -> str:
        return "geometric" if self.geometric else "appearance"

    def failed_gates(self, th: "Thresholds") -> List[str]:
        """Names of the detection gates (sec. 4.1) this instance fails; empty when it is changed."""
        low = self.score < effective_tau_inst(th, self.noise)  # tau_inst, or min(tau_inst, tau_snr sigma_t)
        incoherent = th.tau_phi > 0 and self.phi < th.tau_phi
        if (low or incoherent) and th.tau_inst_low > 0 and self.score >= th.tau_inst_low and \
                self.phi >= th.tau_phi_high:
            low = incoherent = False  # the second tier passes (module docstring)
        shade = th.tau_shade > 0 and self.shading < th.tau_shade and self.vacancy < th.tau_vac
        same = th.tau_colour > 0 and self.colour is not None and self.colour < th.tau_colour and \
            self.vacancy < th.tau_vac
        gates = (("no anchors", self.n_anchors == 0), ("score < tau_inst", low),
                 ("psi < tau_anc", self.psi < th.tau_anc * self.occupancy), ("phi < tau_phi", incoherent),
                 ("shading < tau_shade", shade), ("colour < tau_colour", same),
                 ("mutual < tau_mutual", self.unmarked_by_mutual(th)))
        return [name for name, failed in gates if failed]

    def failed_geo_gates(self, th: "Thresholds") -> List[str]:
        """Names of the geometric gates (sec. 4.2) this instance fails; empty when it is geometric (by the PlenoCI
        gates or by its vacancy)."""
        if self.changed and self.vacancy >= th.tau_vac:
            return []
        out = [] if self.changed else ["not changed"]
        if self.geo_score < th.tau_inst_geo:
            out.append("geo score < tau_inst_geo")
        if self.geo_psi < th.tau_anc_geo * self.occupancy:
            out.append("geo psi < tau_anc_geo")
        if self.geo_mass < th.tau_geo:
            out.append("mass < tau_geo")
        if self.mean_wgeo < th.tau_wgeo:
            out.append("mean w_geo < tau_wgeo")
        if out and out != ["not changed"]:
            out.append("vacancy < tau_vac")
        return out


def counterpart_gap(means: Sequence[np.ndarray], sigmas: Sequence[np.ndarray], opacities: Sequence[np.ndarray],
                    min_opacity: Optional[float] = None, return_index: bool = False):
    """Per Gaussian of each model: the distance to the nearest Gaussian of the other model with opacity >=
    ``min_opacity`` (default the global preset's: one gap per pair, which the diff, the threshold searches over
    min_opacity and the diagnosis all share), in units of the Gaussian's own extent -- its largest standard
    deviation ``sigmas`` [N_t] (``exp`` of its largest log scale). ``means`` [N_t,3] in one frame for both models,
    with ``sigmas`` in the same units (any uniform scale: the ratio does not depend on it), ``opacities`` [N_t].
    A model without counted Gaussians gives +inf for every Gaussian of the other (all vacant). With
    ``return_index`` it returns ``((gap_0, gap_1), (index_0, index_1))``: ``index_t`` [N_t] int64, the nearest counted
    Gaussian of the other model (its index in that model; -1 where it has none), for the shading test.

    Why the Gaussian's own extent (2026-12-17): the unit was first the model's spacing, the median over its
    Gaussians of the mean distance to their 4 nearest neighbours. On the suite's CPU models that spacing is close to the
    median sigma (0.021-0.031 vs 0.022-0.031 on three calib pairs), but on the 160x120 demo models (1,584 Gaussians,
    800 steps) MCMC's clones packed it to 0.003-0.004 against a median sigma of 0.037, so every instance, the
    repainted box and the floor included, had vacancy 0.81-1.00 and the repaint came out geometric. In units of
    each Gaussian's sigma the same models give 0.00-0.04 on the unchanged and repainted instances and 0.40-0.83 on
    the instances the diff found changed geometrically (the moved box's two sides among them)."""
    from scipy.spatial import cKDTree  # deferred: scipy.spatial is slow to import and only the gating needs it

    mo = float(_PRESET["min_opacity"]) if min_opacity is None else float(min_opacity)
    pts = [np.asarray(m, dtype=np.float64).reshape(-1, 3) for m in means]
    sig = [np.asarray(s, dtype=np.float64).reshape(-1) for s in sigmas]
    keep = [np.asarray(o, dtype=np.float64).reshape(-1) >= mo for o in opacities]
    for t in (0, 1):
        if not (len(pts[t]) == len(sig[t]) == len(keep[t])):
            raise ValueError(f"counterpart_gap: model {t} has {len(pts[t])} means, {len(sig[t])} sigmas and "
                             f"{len(keep[t])} opacities")
    trees = [cKDTree(p[k]) if k.any() else None for p, k in zip(pts, keep)]
    out, index = [], []
    for t in (0, 1):
        other = trees[1 - t]
        if other is None:
            out.append(np.full(len(pts[t]), np.inf))
            index.append(np.full(len(pts[t]), -1, dtype=np.int64))
            continue
        d, j = other.query(pts[t], workers=-1)  # exact queries on every core: same result, 1M Gaussians ~26 s on one
        index.append(np.nonzero(keep[1 - t])[0][j].astype(np.int64))
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(np.where(sig[t] > 0, d / np.maximum(sig[t], 1e-300), np.where(d > 0, np.inf, 0.0)))
    if return_index:
        return (out[0], out[1]), (index[0], index[1])
    return out[0], out[1]


def dc_rgb(g) -> np.ndarray:
    """[N,3] float64: each Gaussian's view-independent colour, its SH degree-0 term (``0.5 + C0 f_dc``) clipped
    to [0, 1]."""
    from ..render.sh import C0  # deferred: the render package is heavy and only callers with models need it

    return np.clip(g.features_dc.detach().cpu().double().numpy().reshape(len(g), -1)[:, :3] * C0 + 0.5, 0.0, 1.0)


def models_gap(models: Sequence, return_index: bool = False):
    """:func:`counterpart_gap` of two ``Gaussians`` models (before, after) in their shared model frame: their
    centres, each Gaussian's largest standard deviation (``exp`` of its largest log scale) and their opacities
    (``return_index`` as there: also each Gaussian's nearest counted Gaussian of the other model). The one call that
    the diff's ``ModelGeometry`` (which the diagnosis builds too) makes."""
    def np64(t: Tensor) -> np.ndarray:
        return t.detach().cpu().double().numpy()

    return counterpart_gap([np64(g.means) for g in models], [np.exp(np64(g.scales).max(-1)) for g in models],
                           [np64(g.opacity()).reshape(-1) for g in models], return_index=return_index)


def _with_partner(rgb: np.ndarray, partner: np.ndarray, counted: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
    """(colours [N,3], partners' colours [N,3], use [N] bool) as float64 tensors for the colour-reading gates:
    ``use`` marks the counted Gaussians that have a partner (a finite row of ``partner``)."""
    c = torch.as_tensor(np.asarray(rgb), dtype=torch.float64).reshape(-1, 3)
    p = torch.as_tensor(np.asarray(partner), dtype=torch.float64).reshape(-1, 3)
    return c, p, counted & torch.isfinite(p).all(-1)


def _colour_difference(rgb: np.ndarray, partner: np.ndarray, counted: Tensor) -> Tuple[Tensor, Tensor, float]:
    """(d [N] = |c_i - p_i|_1, use [N] bool, D_t) for the colour test and the per-Gaussian trim: ``use`` as in
    :func:`_with_partner`; D_t the mean of d over ``use``, the pair's typical colour difference between neighbours
    of the two models (0 when no Gaussian has a partner). d is NaN where a Gaussian has no partner."""
    c, p, use = _with_partner(rgb, partner, counted)
    d = (c - p).abs().sum(-1)
    return d, use, float(d[use].mean()) if bool(use.any()) else 0.0


def shading_ratio(rgb: np.ndarray, partner: np.ndarray, idv: Tensor, counted: Tensor, n_inst: int) -> Tensor:
    """[n_inst] float64: per instance, the share of its colour change that one brightness factor leaves
    unexplained, ``q_m = sum_i |c_i - g_m p_i|_1 / sum_i |c_i - p_i|_1`` over its counted Gaussians i with a
    partner, where c_i is the Gaussian's :func:`dc_rgb` colour ([N,3] ``rgb``), p_i its partner's (``partner``: the
    nearest counted Gaussian of the other model, ``changes.ModelGeometry.partner_rgb``; NaN rows are skipped) and ``g_m = sum c.p /
    sum p.p`` the least-squares gain, one for the three channels (module docstring, the shading test). ``idv`` [N]
    instance of each Gaussian (>= 0), ``counted`` [N] bool. 1 where the instance has no such Gaussian or no change."""
    c, p, use = _with_partner(rgb, partner, counted)
    ii = idv[use]
    c, p = c[use], p[use]
    z = lambda: torch.zeros(n_inst, dtype=torch.float64)  # noqa: E731
    cp = z().index_add_(0, ii, (c * p).sum(-1))
    pp = z().index_add_(0, ii, (p * p).sum(-1))
    gain = torch.where(pp > 1e-12, cp / pp.clamp_min(1e-12), torch.ones_like(pp))
    den = z().index_add_(0, ii, (c - p).abs().sum(-1))
    num = z().index_add_(0, ii, (c - gain[ii, None] * p).abs().sum(-1))
    return torch.where(den > 1e-12, num / den.clamp_min(1e-12), torch.ones_like(den))


def colour_ratio(rgb: np.ndarray, partner: np.ndarray, idv: Tensor, counted: Tensor, n_inst: int) -> Tensor:
    """[n_inst] float64: per instance, ``c_m = D_m / D_t`` of the colour test (module docstring), where ``D_m`` is the
    mean over its counted Gaussians i with a partner of ``|c_i - p_i|_1`` (their :func:`dc_rgb` colours ``rgb`` [N,3]
    and their partners' ``partner`` [N,3], NaN rows skipped, as :func:`shading_ratio`) and ``D_t`` the same mean over
    every counted Gaussian of the model: the pair's typical colour difference between neighbours of the two models
    (texture misregistration, noise, exposure), which no single change dominates. ``idv`` [N] instance of each
    Gaussian (>= 0), ``counted`` [N] bool. NaN where an instance has no such Gaussian or the model has no colour
    difference at all (a NaN never fails the gate)."""
    d, use, dt = _colour_difference(rgb, partner, counted)
    nan = torch.full((n_inst,), float("nan"), dtype=torch.float64)
    if dt <= 1e-12:
        return nan
    d, ii = d[use], idv[use]
    s = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, ii, d)
    n = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, ii, torch.ones_like(d))
    return torch.where(n > 0, s / n.clamp_min(1) / dt, nan)


def kept_gaussians(rgb: np.ndarray, partner: np.ndarray, gap: np.ndarray, counted: Tensor, vacancy_radius: float,
                   ratio: float) -> Tensor:
    """[N] bool: the Gaussians that kept their place and colour -- counted, with a partner within
    ``vacancy_radius`` of their own sigmas (``gap``, :func:`counterpart_gap`) whose :func:`dc_rgb` colour differs
    from theirs (|c_i - p_i|_1) by less than ``ratio`` times the model's mean difference D_t (as in
    :func:`colour_ratio`). ``rgb``, ``partner`` [N,3] (NaN rows: no partner), ``counted`` [N] bool."""
    d, use, dt = _colour_difference(rgb, partner, counted)
    if not bool(use.any()):
        return torch.zeros(len(d), dtype=torch.bool)
    near = torch.as_tensor(np.asarray(gap).reshape(-1) <= vacancy_radius)
    return use & near & (d < ratio * dt)


def typical_anchor_change(dbar: Tensor) -> float:
    """mu_t of the score's prior and relative form (module docstring): the median of the per-anchor mean change
    dbar [A] over all anchors of a model (0 without anchors)."""
    return float(dbar.median()) if dbar.numel() else 0.0


def anchor_noise(dbar: Tensor, mu: float) -> float:
    """sigma_t of the noise-scaled threshold (module docstring): 1.4826 x the median absolute deviation of the
    per-anchor mean changes dbar [A] from mu_t (the standard deviation for Gaussian noise; robust to the changed
    anchors, a minority); 0 without anchors."""
    return 1.4826 * float((dbar - mu).abs().median()) if dbar.numel() else 0.0


def effective_tau_inst(th: "Thresholds", noise: float) -> float:
    """The score threshold of an instance: tau_inst, or ``min(tau_inst, tau_snr * sigma_t)`` with the noise-scaled
    threshold on (``tau_snr > 0``; module docstring)."""
    return min(th.tau_inst, th.tau_snr * noise) if th.tau_snr > 0 else th.tau_inst


FIT_MIN_ANCHOR_FRACTION = 0.159
"""The smallest anchor fraction f_t among the models the preset's occupancy gate tau_anc was fitted on (f_t
0.159-0.467, median 0.311; ``benchmarks/results_anchor_fraction_calib_fitdata_s23_2026-12-24.json``). A model under
it is denser than any of them (e.g. GPU models of 50,000 Gaussians at 160x120: f_t 0.13-0.19): ns-plenoci-diff says
so in its log and in report.json ``occupancy_gates`` (``below_fit_range``)."""


def occupancy_scale(n_anchors: float, n_counted: float, anchor_fraction_ref: float) -> float:
    """The factor on tau_anc and tau_anc_geo for a model with ``n_anchors`` anchors among ``n_counted`` primitives of
    opacity >= min_opacity: ``min(1, f_t / f_ref)`` with f_t = n_anchors / n_counted (module docstring); 1 when
    ``anchor_fraction_ref`` is 0 (off) or the model has no primitives."""
    if anchor_fraction_ref <= 0 or n_counted <= 0:
        return 1.0
    return min(1.0, (n_anchors / n_counted) / anchor_fraction_ref)


def model_occupancy(ev: ModelEvidence, instance_ids: Tensor, opacity: Tensor, th: Thresholds) -> Dict[str, float]:
    """One model's occupancy gates, as :func:`gate_model` applies them: its anchor fraction f_t (anchors among the
    primitives with an instance id and opacity >= min_opacity, over those primitives), the factor
    :func:`occupancy_scale` puts on both gates, the gates tau_anc and tau_anc_geo after it, and whether f_t is under
    :data:`FIT_MIN_ANCHOR_FRACTION`. report.json ``occupancy_gates`` writes it per model, so a user sees whether the
    gates were scaled on their models and whether those models are denser than the preset's fit data."""
    ids = instance_ids.cpu().long()
    counted = (ids >= 0) & (opacity.detach().cpu().reshape(-1) >= th.min_opacity)
    n_counted, n_anc = float(counted.sum()), float((counted & (ev.count > 0)).sum())
    occ = occupancy_scale(n_anc, n_counted, th.anchor_fraction_ref)
    f_t = n_anc / n_counted if n_counted > 0 else 0.0
    return {"anchor_fraction": f_t, "counted_primitives": int(n_counted), "anchors": int(n_anc),
            "anchor_fraction_ref": th.anchor_fraction_ref, "gate_scale": occ,
            "tau_anc": th.tau_anc * occ, "tau_anc_geo": th.tau_anc_geo * occ,
            "below_fit_range": bool(n_counted > 0 and f_t < FIT_MIN_ANCHOR_FRACTION)}


def gate_model(ev: ModelEvidence, instance_ids: Tensor, opacity: Tensor, th: Thresholds, model: int,
               all_instances: bool = False, gap: Optional[np.ndarray] = None,
               shade_rgb: Optional[Tuple[np.ndarray, np.ndarray]] = None):
    """Decide changed / geometric per instance of one model. ``gap`` [N]: :func:`counterpart_gap` of this model
    (None: no vacancy test, the PlenoCI gates alone). ``shade_rgb``: (its Gaussians' :func:`dc_rgb` colours [N,3],
    their partners' [N,3]: ``changes.ModelGeometry.shade``) for the shading test of ``tau_shade`` (None: no shading test;
    the test also needs ``gap``, since a vacant instance is exempt). Returns (changed[N] bool, geometric[N] bool, decisions for
    every instance that has at least one anchor -- or for every instance id present, with ``all_instances``)."""
    ids = instance_ids.cpu().long()
    N = ids.shape[0]
    valid = ids >= 0
    if not bool(valid.any()):
        return torch.zeros(N, dtype=torch.bool), torch.zeros(N, dtype=torch.bool), []
    n_inst = int(ids.max()) + 1
    idv = ids.clamp_min(0)
    counted = valid & (opacity.detach().cpu().reshape(-1) >= th.min_opacity)
    size = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[counted], torch.ones(int(counted.sum()),
                                                                                             dtype=torch.float64))
    anchor = valid & (ev.count > 0)
    dbar = torch.where(ev.count > 0, ev.delta_sum / ev.count.clamp_min(1), torch.zeros_like(ev.delta_sum))
    n_anc = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[anchor], torch.ones(int(anchor.sum()),
                                                                                            dtype=torch.float64))
    s_sum = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[anchor], dbar[anchor])
    mu = typical_anchor_change(dbar[anchor])
    noise = anchor_noise(dbar[anchor], mu)
    score = (s_sum + th.score_prior * mu) / (n_anc + th.score_prior).clamp_min(1e-12) - th.score_relative * mu
    score = torch.where(n_anc > 0, score, torch.zeros_like(score))  # module docstring (paper: k = r = 0)
    psi = n_anc / size.clamp_min(1)
    gates = model_occupancy(ev, ids, opacity, th)
    occ, tau_anc, tau_anc_geo = gates["gate_scale"], gates["tau_anc"], gates["tau_anc_geo"]  # this model's gates
    # phi_m's changed anchors (module docstring), measured from the score's own reference r mu_t
    hot = anchor & (dbar - th.score_relative * mu > min(th.phi_level, th.phi_sigmas * noise))
    phi = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[hot], torch.ones(int(hot.sum()),
                                                                                      dtype=torch.float64))
    phi = phi / n_anc.clamp_min(1)
    first = score >= effective_tau_inst(th, noise)
    if th.tau_phi > 0:
        first &= phi >= th.tau_phi
    if th.tau_inst_low > 0:  # the second tier (module docstring)
        first |= (score >= th.tau_inst_low) & (phi >= th.tau_phi_high)
    changed_inst = (n_anc > 0) & first & (psi >= tau_anc)
    geo_anchor = valid & (ev.wgeo_sum > 0)
    dgeo = torch.where(ev.wgeo_sum > 0, ev.wgeo_delta_sum / ev.wgeo_sum.clamp_min(1e-12), torch.zeros_like(ev.wgeo_sum))
    n_ganc = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[geo_anchor],
                                                                 torch.ones(int(geo_anchor.sum()), dtype=torch.float64))
    g_sum = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[geo_anchor], dgeo[geo_anchor])
    geo_score = g_sum / n_ganc.clamp_min(1)
    geo_psi = n_ganc / size.clamp_min(1)
    mass = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[valid], ev.wgeo_sum[valid])
    n_pl = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[valid], ev.plenoci_count[valid])
    mean_wgeo = mass / n_pl.clamp_min(1)
    geo_plenoci = (n_ganc > 0) & (geo_score >= th.tau_inst_geo) & (geo_psi >= tau_anc_geo) & \
        (mass >= th.tau_geo) & (mean_wgeo >= th.tau_wgeo)  # sec. 4.2 (+ tau_wgeo)
    vacancy = torch.zeros(n_inst, dtype=torch.float64)
    if gap is not None:  # opacity-weighted share of the instance's counted Gaussians without a counterpart (ours)
        op = opacity.detach().cpu().reshape(-1).double()
        vac = torch.as_tensor(np.asarray(gap) > th.vacancy_radius, dtype=torch.float64)
        w = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[counted], op[counted])
        vacancy = torch.zeros(n_inst, dtype=torch.float64).index_add_(0, idv[counted], (op * vac)[counted]) / \
            w.clamp_min(1e-12)
    shading = torch.ones(n_inst, dtype=torch.float64)
    colour = torch.full((n_inst,), float("nan"), dtype=torch.float64)
    if shade_rgb is not None:
        shading = shading_ratio(shade_rgb[0], shade_rgb[1], idv, counted, n_inst)
        colour = colour_ratio(shade_rgb[0], shade_rgb[1], idv, counted, n_inst)
        if th.tau_shade > 0 and gap is not None:  # the shading test (module docstring)
            changed_inst &= ~((shading < th.tau_shade) & (vacancy < th.tau_vac))
        if th.tau_colour > 0 and gap is not None:  # the colour test (module docstring); NaN compares False
            changed_inst &= ~((colour < th.tau_colour) & (vacancy < th.tau_vac))
    geo_inst = changed_inst & (geo_plenoci | (vacancy >= th.tau_vac))
    changed = valid & changed_inst[idv]
    geometric = valid & geo_inst[idv]
    decisions: List[InstanceDecision] = []
    n_prim = torch.bincount(idv[valid], minlength=n_inst)
    rows = torch.nonzero((n_prim > 0) if all_instances else (n_anc > 0)).reshape(-1).tolist()
    cols = [x[rows].tolist() for x in (n_prim, n_anc, score, psi, changed_inst, geo_score, geo_psi, mass, mean_wgeo,
                                        n_pl, geo_inst, vacancy, phi, shading, colour)]  # one conversion per column
    for m, npr, na, sc, ps, ch, gs, gp, ms, mw, npl, gi, vc, ph, sh, co in zip(rows, *cols):
        decisions.append(InstanceDecision(
            model=model, instance=m, n_primitives=int(npr), n_anchors=int(na), score=sc, psi=ps, changed=bool(ch),
            geo_score=gs, geo_psi=gp, geo_mass=ms, mean_wgeo=mw, n_plenoci_rays=int(npl), geometric=bool(gi),
            vacancy=vc, noise=noise, phi=ph, occupancy=occ, shading=sh, colour=None if co != co else co))
    return changed, geometric, decisions


def indicators(changed: Tensor, geometric: Tensor) -> Tensor:
    """[N,3] per-Gaussian change channels rendered into masks: (changed, geometric, appearance)."""
    c = changed.float()
    g = (changed & geometric).float()
    return torch.stack([c, g, c - g], -1)
