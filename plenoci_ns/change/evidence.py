"""Change evidence between two instance-aware 3DGS models (paper sec. 4.1-4.2), accumulated per primitive.

For every sample view k both models are rendered with PlenoCI (which renders the view itself with derivatives and a
3x3 camera array around it). Two ray sets are scored with eq. 10 (eqn:generalising_ray_change; "eq. 8" in the
issues), ``delta = w_rgb delta_rgb + w_feat delta_feat``:

- edge rays R^e (detection): Canny edges of each model's render, each edge pixel displaced ``displacement_px``
  pixels towards the foreground, i.e. against the rendered depth gradient (``p' = p - s * grad D / |grad D|``,
  computed with the depth of the model whose edge it is; no displacement where |grad D| is below
  ``min_depth_grad`` of the median depth per pixel, i.e. on texture edges of one surface). The displacement puts the
  ray on the occluding (front) side of a depth edge, where both the colour and the DINOv2 patch are the
  foreground object's rather than a blend of the two sides. R^e_0 u R^e_1 is a set: a displaced pixel reached
  from both models' edges is one ray;
- PlenoCI rays R (classification): pixels where either model's PlenoCI mask is set, weighted by
  ``w_geo = |e_0 - e_1|`` (sec. 4.2, eq. 12) at the mask pixel, with the same displacement. R_0 u R_1 is a set in
  the same way (one ray per displaced pixel; where several mask pixels land on one, its w_geo is their maximum).
  Until 2026-12-15 a pixel in both models' masks was counted twice in the mass sum w_geo and in mean w_geo.

``delta_rgb`` (``EvidenceConfig.rgb_error``): ``"channel_mean"`` (ours, the default: the mean over channels of
|rgb_0 - rgb_1|, in [0, 1]) or ``"l1"`` (the paper's "L1 error" read as the L1 norm over the three channels,
= 3 x channel_mean, in [0, 3]). The two differ only by the factor 3 on the RGB term, i.e. the relative weight of
RGB vs features; the threshold preset was fitted with channel_mean, which is why it stays the default (see
configs/change.yaml). ``delta_feat`` is the cosine dissimilarity of the two renders' features there
(``plenoci_ns.change.features``). Each ray's delta is pooled into the frontmost of the two models' dominant
primitives (argmax alpha_i T_i) at that pixel: the one whose centre has the smaller camera depth (sec. 4.1).

Two steps, so that thresholds can be searched without rendering again:

1. :func:`collect_rays` renders one view and returns a :class:`RayTable`: every Canny-edge pixel of either model
   with its displaced pixel, both models' lambda2 there, delta_rgb and delta_feat at the displaced pixel and the
   primitive it pools into. Nothing in it depends on tau2, T, rgb_error or the gating thresholds.
2. :func:`pool_evidence` turns the tables into per-primitive sums (:class:`ModelEvidence`) for given tau2, T and
   rgb_error. ``gather_evidence`` is these two steps; ``ns-plenoci-diff`` saves the tables as ``evidence.pt``
   (:func:`save_evidence`), which ``ns-plenoci-eval --diagnose`` and ``ns-plenoci-calibrate`` read.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Literal, Optional, Sequence, Tuple, get_args

import torch
from torch import Tensor

from ..plenoptic import PlenoCIConfig, default_config, plenoci
from ..plenoptic.plenoci import canny_edges
from ..render import Camera, Gaussians, render
from .features import cosine_dissimilarity

EVIDENCE_FILE_VERSION = 1
_RETIRED_KEYS = ("canny_low", "canny_high")
"""EvidenceConfig fields of older evidence.pt files that no longer exist (the edge rays use PlenoCI's Canny since
2026-12-15; the files' ray tables are unaffected)."""
RGB_ERRORS = ("channel_mean", "l1")
Photometric = Literal["none", "affine", "gain", "exposure"]
PHOTOMETRIC = get_args(Photometric)
#: ``photometric="exposure"``: a view's change counts as an exposure change when its per-channel gains agree within
#: this ratio and every offset is under EXPOSURE_MAX_OFFSET (:func:`exposure_gain`)
EXPOSURE_MAX_GAIN_RATIO = 1.03
EXPOSURE_MAX_OFFSET = 0.02


def _fit_on_best(x: Tensor, y: Tensor, fit: Callable, predict: Callable, keep: float):
    """``fit(x, y)`` by least squares, then twice again on the ``keep`` share of the rows (pixels) with the smallest
    L1 residual ``|predict(params, x) - y|``: a changed object's pixels are outliers of a global colour change."""
    params = fit(x, y)
    for _ in range(2):  # drop the worst (1 - keep) of the pixels, refit
        r = (predict(params, x) - y).abs().sum(-1)
        use = r <= torch.quantile(r, keep)
        params = fit(x[use], y[use])
    return params


def photometric_affine(rgb0: Tensor, rgb1: Tensor, valid: Tensor, keep: float = 0.8) -> Tuple[Tensor, Tensor]:
    """Per-channel gain and offset (a [3], b [3]) with ``a * rgb0 + b ~ rgb1`` on the ``valid`` pixels ([H,W] bool;
    rgb [H,W,3]): least squares, then again on the ``keep`` share of the pixels with the smallest residual (a
    changed object's pixels are outliers of a global exposure change; two refits). Identity when fewer than 16 pixels are valid."""
    a = torch.ones(3, dtype=rgb0.dtype, device=rgb0.device)
    b = torch.zeros(3, dtype=rgb0.dtype, device=rgb0.device)
    if int(valid.sum()) < 16:
        return a, b
    x, y = rgb0[valid].double(), rgb1[valid].double()  # [P,3]

    def fit(xs, ys):
        xm, ym = xs.mean(0), ys.mean(0)
        var = ((xs - xm) ** 2).mean(0)
        gain = torch.where(var > 1e-12, ((xs - xm) * (ys - ym)).mean(0) / var.clamp_min(1e-12), torch.ones_like(var))
        return gain, ym - gain * xm

    gain, off = _fit_on_best(x, y, fit, lambda ab, xs: ab[0] * xs + ab[1], keep)
    return gain.to(rgb0.dtype), off.to(rgb0.dtype)


def photometric_gain(rgb0: Tensor, rgb1: Tensor, valid: Tensor, keep: float = 0.8) -> Tensor:
    """One gain ``a`` (a scalar tensor) with ``a * rgb0 ~ rgb1`` on the ``valid`` pixels ([H,W] bool; rgb [H,W,3]),
    the same for the three channels and with no offset: least squares through the origin, then again on the ``keep``
    share of the pixels with the smallest residual (two refits, as :func:`photometric_affine`). An exposure change
    multiplies every channel of every pixel by one factor, in the linear image and -- for a power-law tone curve --
    in the displayed one too, so this is its model; unlike a per-channel gain and offset it cannot absorb a new
    colour (a repaint changes the channels' ratios) nor the re-coloured, moved light of a relighting beyond its
    overall level. Identity when fewer than 16 pixels are valid."""
    one = torch.ones((), dtype=rgb0.dtype, device=rgb0.device)
    if int(valid.sum()) < 16:
        return one
    x, y = rgb0[valid].double().reshape(-1, 3), rgb1[valid].double().reshape(-1, 3)

    def fit(xs, ys):
        den = (xs * xs).sum()
        return (xs * ys).sum() / den if float(den) > 1e-12 else torch.ones((), dtype=xs.dtype)

    return _fit_on_best(x, y, fit, lambda a, xs: a * xs, keep).to(rgb0.dtype)


def exposure_gain(rgb0: Tensor, rgb1: Tensor, valid: Tensor) -> Tensor:
    """The exposure change of one view as one gain (a scalar tensor), or 1 when the view's change is not one: the
    per-channel gains of :func:`photometric_affine` must agree within ``EXPOSURE_MAX_GAIN_RATIO`` and its offsets
    stay under ``EXPOSURE_MAX_OFFSET`` (the signature of one factor on every channel), and then the gain is
    :func:`photometric_gain`'s. A relighting (a moved, re-coloured light) changes the channels by different factors
    with offsets and is left alone, as is a white-balance change. Measured per sample view on calib pairs
    (twenty-ninth session, BENCHMARKS.md "Candidate PX"): darkening exposure pairs channel ratios 1.001-1.017,
    offsets 0.002-0.022; relit pairs 1.017-1.361 and 0.017-0.23, no view under both limits."""
    a, b = photometric_affine(rgb0, rgb1, valid)
    if float(a.min()) <= 0 or float(a.max() / a.min()) > EXPOSURE_MAX_GAIN_RATIO or float(b.abs().max()) > EXPOSURE_MAX_OFFSET:
        return torch.ones((), dtype=rgb0.dtype, device=rgb0.device)
    return photometric_gain(rgb0, rgb1, valid)


def align_colours(rgb0: Tensor, rgb1: Tensor, valid: Tensor, photometric: str) -> Tensor:
    """The before render ``rgb0`` [H,W,3] aligned onto ``rgb1`` by ``EvidenceConfig.photometric`` (fitted on the
    ``valid`` pixels), clamped to [0, 1]; ``"none"`` returns it unchanged."""
    if photometric == "none":
        return rgb0
    if photometric == "affine":
        gain, off = photometric_affine(rgb0, rgb1, valid)
        return (gain * rgb0 + off).clamp(0.0, 1.0)
    gain = (photometric_gain if photometric == "gain" else exposure_gain)(rgb0, rgb1, valid)
    return (gain * rgb0).clamp(0.0, 1.0)


@dataclass
class EvidenceConfig:
    """How change evidence is gathered (sec. 4.1-4.2). Defaults follow the paper where it states a value."""

    w_rgb: float = 0.5
    """Weight of the RGB term in eq. 10 (the paper: 0.5)."""
    w_feat: float = 0.5
    """Weight of the feature cosine-dissimilarity term in eq. 10 (the paper: 0.5)."""
    rgb_error: str = "channel_mean"
    """delta_rgb: 'channel_mean' (ours: mean over channels of |delta rgb|, in [0,1]) or 'l1' (the paper's L1 error
    over the three channels, = 3 x channel_mean). Why channel_mean is the default: configs/change.yaml."""
    displacement_px: float = 2.0
    """Edge pixels move this many pixels towards the foreground (against the rendered depth gradient)."""
    min_depth_grad: float = 0.01
    """No displacement where |grad depth| per pixel is below this fraction of the median depth (one surface)."""
    use_plenoci: bool = True
    """Also gather PlenoCI-weighted evidence for classification (sec. 4.2)."""
    photometric: Photometric = "exposure"
    """How the two renders' colours are aligned before the colour change is taken. "exposure" (the default since
    2026-12-24, ours; BENCHMARKS.md "An appearance calib set"): in each sample view whose change is an exposure
    change -- per-channel gains within 3 %, offsets under 0.02 (:func:`exposure_gain`) -- the before render is
    scaled by one gain; a relighting is left alone. "none": no alignment (the paper). "gain": always one gain per
    view (:func:`photometric_gain`). "affine" maps the before render's colours onto the after render's by a
    per-view, per-channel gain and offset before delta_rgb is taken (:func:`photometric_affine`: least squares over
    the pixels both models cover, refitted on the 80 % best-fitting pixels so that the changed ones do not pull it).
    An exposure change scales every pixel's colour and raises delta_rgb on every edge ray, most on bright uniform
    surfaces such as walls; a changed object is a small share of the pixels and stays outside the fit.
    Measured on the suite's two calib scales (2026-12-17, BENCHMARKS.md "Photometric alignment"): no change at the
    global preset's thresholds; refitted, calib mIoU 0.687 vs 0.677 and leave-one-scene-out 0.576 vs 0.545 (FPR
    0.068 % both, over the 0.05 % budget). With ``min_other_views`` on (2026-12-18) it no longer helps: refitted,
    leave-one-scene-out 0.573 at FPR 0.127 % vs 0.584 at 0 % without it ("Rays on surfaces both captures saw")."""
    interior_stride: int = 0
    """Ours (0 = the paper: edge rays only): also score the pixels of a regular grid, every ``interior_stride``
    pixels in x and y, as detection rays (not displaced; pooled like edge rays into the frontmost dominant
    primitive; a grid pixel that is also an edge ray's displaced pixel counts once). Edge rays see a change inside
    a uniform surface -- a repainted panel, a retextured flat on the floor -- only along its outline, where the
    pixels mix object and background; grid rays see its inside. Stored in the ray tables with flag bit 2, so a
    table collected with it can be pooled either way (``interior_stride = 0`` at pooling ignores those rows).
    Measured on the suite's two calib scales (2026-12-17, BENCHMARKS.md "Grid rays"): stride 4 scored worse than
    edge rays alone (calib mIoU 0.645 vs 0.677 with each refitted, leave-one-scene-out 0.521 vs 0.545; grid rays
    on a pair with exposure and trajectory nuisances flag the background), so the default stays 0. Re-measured
    with ``min_other_views`` and the photometric alignment on (2026-12-18): leave-one-scene-out 0.591 at FPR
    0.068 %, over the budget; still off."""
    min_other_views: int = 1
    """Ours (0 = the paper: every ray counts): a ray's delta counts -- as an edge ray and as a PlenoCI ray -- only
    where the primitive it pools into lies inside at least this many training views of the *other* capture
    (:func:`views_containing`: its centre in front of the camera and inside the image; occlusion is not tested).
    Where the two captures' trajectories differ, a surface that one capture never saw is a guess in that capture's
    model, and the two renders differ there although nothing changed; a change there could not be told from a
    guess anyway. The sample views are the after capture's training views, so the test only bites on the after
    model's primitives that the before capture did not see. Needs both captures' training cameras (ns-plenoci-diff
    reads them; evidence.pt stores each primitive's count, so ns-plenoci-calibrate can pool either way). In-memory
    callers pass ``train_cams`` to ``detect.diff_models`` (or ``other_views`` to :func:`gather_evidence`), or set 0.
    Measured on the suite's two calib scales (2026-12-18, BENCHMARKS.md "Rays on surfaces both captures saw"): at
    the global preset calib mIoU 0.633 -> 0.671 with FPR 0 (one pair changes: the removal with a trajectory
    nuisance, 0.08 -> 0.57 at 96x72 and 0.47 -> 0.66 at 128x96), the same for every k in 1..5: the default is 1."""

    def __post_init__(self):
        if self.rgb_error not in RGB_ERRORS:
            raise ValueError(f"rgb_error must be one of {RGB_ERRORS}, got {self.rgb_error!r}")
        if self.photometric not in PHOTOMETRIC:
            raise ValueError(f"photometric must be one of {PHOTOMETRIC}, got {self.photometric!r}")
        if self.min_other_views < 0:
            raise ValueError(f"min_other_views must be >= 0, got {self.min_other_views}")


def views_containing(points: Tensor, cams: Sequence[Camera]) -> Tensor:
    """[N] int64: in how many of ``cams`` each point of ``points`` [N,3] lies in front of the camera and projects
    inside its image (pixel coordinates in [0, W) x [0, H)). Occlusion is not tested: an upper bound on the views
    that observed it. For :attr:`EvidenceConfig.min_other_views`. An occlusion test (the primitive's own model's
    depth at those views, benchmarks/occlusion_other_views.py) changed no calib figure at min_other_views 1, on
    any of the three calib scales (BENCHMARKS.md "Occlusion in min_other_views"), so the count stays this simple."""
    count = torch.zeros(points.shape[0], dtype=torch.long, device=points.device)
    for cam in cams:
        cam = cam.to(device=points.device, dtype=points.dtype)
        p = (points - cam.origin) @ cam.rotation_cv()  # camera coordinates, OpenCV axes (z forward)
        z = p[:, 2]
        zs = z.clamp_min(1e-9)
        u = cam.fx * p[:, 0] / zs + cam.cx
        v = cam.fy * p[:, 1] / zs + cam.cy
        count += ((z > 1e-9) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height)).long()
    return count


def rgb_scale(rgb_error: str) -> float:
    """Factor from the stored channel-mean |delta rgb| to the configured delta_rgb."""
    if rgb_error not in RGB_ERRORS:
        raise ValueError(f"rgb_error must be one of {RGB_ERRORS}, got {rgb_error!r}")
    return 3.0 if rgb_error == "l1" else 1.0


@dataclass
class ModelEvidence:
    """Per-primitive evidence of one model (N = its number of Gaussians)."""

    count: Tensor  # [N] edge rays pooled into each primitive
    delta_sum: Tensor  # [N] sum of their delta
    wgeo_sum: Tensor  # [N] sum of w_geo over PlenoCI rays pooled into each primitive
    wgeo_delta_sum: Tensor  # [N] sum of w_geo * delta
    plenoci_count: Tensor  # [N] PlenoCI rays pooled into each primitive

    @classmethod
    def zeros(cls, n: int) -> "ModelEvidence":
        z = torch.zeros(n, dtype=torch.float64)
        return cls(z.clone(), z.clone(), z.clone(), z.clone(), z.clone())


@dataclass
class RayTable:
    """Candidate rays of one sample view: one row per Canny-edge pixel of each model's render (a pixel on both
    models' edges has two rows). Row order: model 0's edge pixels, then model 1's, each in raster order."""

    height: int
    width: int
    src: Tensor  # [Q,2] int64 (y, x) edge pixel
    model: Tensor  # [Q] int64: whose render the edge is on (0 before, 1 after; 2: a grid ray, on neither)
    flags: Tensor  # [Q] int64 bit 0: edge ray; bit 1: PlenoCI candidate (one Canny: PlenoCIConfig's); bit 2: grid ray
    pix: Tensor  # [Q,2] int64 (y, x) displaced pixel (where the ray is scored)
    lam2: Tensor  # [Q,2] float32 lambda2 of model 0 and model 1 at src (NaN without PlenoCI)
    d_rgb: Tensor  # [Q] float32 channel mean of |rgb_0 - rgb_1| at pix
    d_feat: Tensor  # [Q] float32 cosine dissimilarity of the features at pix
    target_model: Tensor  # [Q] int64: model of the frontmost dominant primitive at pix (-1: none)
    target_id: Tensor  # [Q] int64: that primitive (-1: none)

    FIELDS = ("src", "model", "flags", "pix", "lam2", "d_rgb", "d_feat", "target_model", "target_id")

    def to_compact(self) -> Dict[str, Any]:
        """Small dtypes for saving (pixel indices int16, ids int32, values float32)."""
        return {"height": self.height, "width": self.width, "src": self.src.to(torch.int16),
                "model": self.model.to(torch.int8), "flags": self.flags.to(torch.int8), "pix": self.pix.to(torch.int16),
                "lam2": self.lam2.float(), "d_rgb": self.d_rgb.float(), "d_feat": self.d_feat.float(),
                "target_model": self.target_model.to(torch.int8), "target_id": self.target_id.to(torch.int32)}

    @classmethod
    def from_compact(cls, d: Dict[str, Any]) -> "RayTable":
        def i(t):
            return t.long()

        return cls(int(d["height"]), int(d["width"]), i(d["src"]), i(d["model"]), i(d["flags"]), i(d["pix"]),
                   d["lam2"].float(), d["d_rgb"].float(), d["d_feat"].float(), i(d["target_model"]),
                   i(d["target_id"]))

    def delta(self, w_rgb: float, w_feat: float, rgb_error: str) -> Tensor:
        """Per-row delta of eq. 10 (float64)."""
        return w_rgb * rgb_scale(rgb_error) * self.d_rgb.double() + w_feat * self.d_feat.double()

    def edge_rays(self, interior: bool = False) -> Tensor:
        """Row indices of the edge rays R^e_0 u R^e_1: one row per distinct displaced pixel (the first); with
        ``interior`` also the grid rays (``EvidenceConfig.interior_stride``), a pixel reached by both counting once."""
        return _first_per_pixel(torch.nonzero(self.flags & (5 if interior else 1)).reshape(-1), self.pix, self.width)

    def plenoci_rays(self, tau2: float, temperature: float) -> Tuple[Tensor, Tensor]:
        """PlenoCI rays R_0 u R_1 for (tau2, T): rows on model t's PlenoCI edges with lambda2_t >= tau2 (the mask of
        model t), one per distinct displaced pixel; returns (row indices, w_geo) with w_geo = |e_0 - e_1| at the
        mask pixel, the maximum over the mask pixels that land on the same displaced pixel (eq. 12)."""
        lam_own = self.lam2.gather(1, self.model.clamp(0, 1)[:, None])[:, 0]
        cand = torch.nonzero(((self.flags & 2) > 0) & (lam_own >= tau2)).reshape(-1)
        if cand.numel() == 0:
            return cand, torch.zeros(0, dtype=torch.float64)
        e = torch.sigmoid((self.lam2[cand].double() - tau2) / temperature)
        w = (e[:, 0] - e[:, 1]).abs()
        lin = self.pix[cand, 0] * self.width + self.pix[cand, 1]
        uniq, inv = torch.unique(lin, return_inverse=True)
        wmax = torch.zeros(uniq.shape[0], dtype=torch.float64).scatter_reduce_(0, inv, w, reduce="amax",
                                                                             include_self=False)
        first = torch.full((uniq.shape[0],), cand.numel(), dtype=torch.long).scatter_reduce_(
            0, inv, torch.arange(cand.numel()), reduce="amin", include_self=True)
        return cand[first], wmax


def _first_per_pixel(rows: Tensor, pix: Tensor, width: int) -> Tensor:
    if rows.numel() == 0:
        return rows
    lin = pix[rows, 0] * width + pix[rows, 1]
    uniq, inv = torch.unique(lin, return_inverse=True)
    first = torch.full((uniq.shape[0],), rows.numel(), dtype=torch.long).scatter_reduce_(
        0, inv, torch.arange(rows.numel()), reduce="amin", include_self=True)
    return rows[first]


@dataclass
class Evidence:
    models: Tuple[ModelEvidence, ModelEvidence]
    n_edge_rays: int = 0
    n_plenoci_rays: int = 0
    per_view: List[Dict] = field(default_factory=list)
    seconds: Dict[str, float] = field(default_factory=dict)
    rays: List[RayTable] = field(default_factory=list)
    """Per sample view, the tables the sums were pooled from (saved as evidence.pt by ns-plenoci-diff)."""
    settings: Dict[str, Any] = field(default_factory=dict)
    """tau2, temperature, w_rgb, w_feat, rgb_error the sums were pooled with."""
    other_views: Optional[Tuple[Tensor, Tensor]] = None
    """Per model, each primitive's count of the other capture's training views containing it
    (:func:`views_containing`; None when the training cameras were not given)."""


def displace_towards_foreground(pix_yx: Tensor, depth: Tensor, alpha: Tensor, dist_px: float,
                                min_grad: float) -> Tensor:
    """Move edge pixels [Q,2] (y, x) ``dist_px`` against the depth gradient (central differences of ``depth``
    [H,W]); pixels on flat depth (|grad| < min_grad * median depth) stay. Returns int64 [Q,2], clipped."""
    H, W = depth.shape
    d = torch.where(alpha > 0.5, depth, torch.full_like(depth, float(depth[alpha > 0.5].max()) if (alpha > 0.5).any()
                                                           else 1.0))
    gy = torch.zeros_like(d)
    gx = torch.zeros_like(d)
    gy[1:-1] = (d[2:] - d[:-2]) / 2
    gx[:, 1:-1] = (d[:, 2:] - d[:, :-2]) / 2
    y, x = pix_yx[:, 0], pix_yx[:, 1]
    g = torch.stack([gy[y, x], gx[y, x]], -1)
    n = g.norm(dim=-1, keepdim=True)
    med = float(d[alpha > 0.5].median()) if (alpha > 0.5).any() else 1.0
    move = (n[:, 0] > min_grad * med)
    step = torch.where(move[:, None], -g / n.clamp_min(1e-12) * dist_px, torch.zeros_like(g))
    out = (pix_yx.to(step.dtype) + step).round().long()
    out[:, 0] = out[:, 0].clamp(0, H - 1)
    out[:, 1] = out[:, 1].clamp(0, W - 1)
    return out


def _camera_z(g: Gaussians, cam: Camera, ids: Tensor) -> Tensor:
    """Camera depth of the centres of Gaussians ``ids`` (inf where id = -1)."""
    R = cam.rotation_cv().to(g.means)
    z = (g.means[ids.clamp_min(0)] - cam.origin.to(g.means)) @ R[:, 2]
    return torch.where(ids >= 0, z, torch.full_like(z, float("inf")))


def frontmost_dominant(g0: Gaussians, g1: Gaussians, cam: Camera, pix: Tensor, dom0: Tensor,
                       dom1: Tensor) -> Tuple[Tensor, Tensor]:
    """(model, id) of the frontmost of the two models' dominant primitives at pixels ``pix`` [Q,2] (sec. 4.1);
    (-1, -1) where neither model covers the pixel."""
    y, x = pix[:, 0], pix[:, 1]
    i0, i1 = dom0[y, x], dom1[y, x]
    z0, z1 = _camera_z(g0, cam, i0), _camera_z(g1, cam, i1)
    to0 = (z0 <= z1) & (i0 >= 0)
    to1 = (~to0) & (i1 >= 0)
    model = torch.where(to0, torch.zeros_like(i0), torch.where(to1, torch.ones_like(i0), torch.full_like(i0, -1)))
    ids = torch.where(to0, i0, torch.where(to1, i1, torch.full_like(i0, -1)))
    return model.long(), ids.long()


def render_pair(g0: Gaussians, g1: Gaussians, cam: Camera, cfg: EvidenceConfig, pcfg: PlenoCIConfig) -> List[Dict]:
    """Both models at one view: PlenoCI outputs (or plain renders when cfg.use_plenoci is off)."""
    cam = cam.to(device=g0.device, dtype=g0.dtype)
    if cfg.use_plenoci:
        return [plenoci(g, cam, pcfg) for g in (g0, g1)]
    return [render(g, cam, backend=pcfg.backend, culling=pcfg.culling) for g in (g0, g1)]


def edge_pixels(p: Sequence[Dict], cfg: EvidenceConfig, pcfg: Optional[PlenoCIConfig] = None
                ) -> List[Tuple[Tensor, Tensor]]:
    """Per model: (edge pixels [Q_t,2] in raster order, flags [Q_t]) -- the source pixels of RayTable. One Canny
    for both ray sets: the edges PlenoCI masked lambda2 with (``PlenoCIConfig.canny_low/high``, configs/plenoci.yaml;
    computed here with the same thresholds when PlenoCI is off). Every edge pixel is an edge ray (bit 0); with
    PlenoCI on it is also a PlenoCI candidate (bit 1), kept where its own lambda2 >= tau2 (eq. 12's mask)."""
    pcfg = pcfg or default_config()
    out = []
    for q in p:
        plen = cfg.use_plenoci and "edges" in q
        e = q["edges"] if plen else canny_edges(q["rgb"], pcfg.canny_low, pcfg.canny_high)
        yx = torch.nonzero(e)
        flags = torch.full((yx.shape[0],), 3 if plen else 1, dtype=torch.long, device=yx.device)
        out.append((yx, flags))
    return out


def collect_rays(g0: Gaussians, g1: Gaussians, cam: Camera, p: Sequence[Dict], feats: Sequence[Tensor], extractor,
                 cfg: EvidenceConfig, pcfg: Optional[PlenoCIConfig] = None) -> RayTable:
    """The RayTable of one view from both models' renders ``p`` and dense features ``feats`` (``pcfg``: the
    PlenoCI settings whose Canny thresholds give the edges, :func:`edge_pixels`)."""
    cam = cam.to(device=g0.device, dtype=g0.dtype)
    H, W = cam.height, cam.width
    src_l, model_l, flag_l, pix_l = [], [], [], []
    for t, ((yx, flags), q) in enumerate(zip(edge_pixels(p, cfg, pcfg), p)):
        src_l.append(yx)
        model_l.append(torch.full((yx.shape[0],), t, dtype=torch.long, device=yx.device))
        flag_l.append(flags)
        pix_l.append(displace_towards_foreground(yx, q["depth"][..., 0], q["alpha"][..., 0], cfg.displacement_px,
                                                 cfg.min_depth_grad))
    if cfg.interior_stride > 0:  # grid rays (ours, EvidenceConfig.interior_stride): after the edge rows
        st = int(cfg.interior_stride)
        gy, gx = torch.meshgrid(torch.arange(st // 2, H, st), torch.arange(st // 2, W, st), indexing="ij")
        yx = torch.stack([gy.reshape(-1), gx.reshape(-1)], -1).to(src_l[0].device)
        src_l.append(yx)
        model_l.append(torch.full((yx.shape[0],), 2, dtype=torch.long, device=yx.device))
        flag_l.append(torch.full((yx.shape[0],), 4, dtype=torch.long, device=yx.device))
        pix_l.append(yx)
    src, model, flags, pix = (torch.cat(v) for v in (src_l, model_l, flag_l, pix_l))
    y, x = pix[:, 0], pix[:, 1]
    if cfg.use_plenoci:
        lam2 = torch.stack([p[0]["lambda2"][src[:, 0], src[:, 1]], p[1]["lambda2"][src[:, 0], src[:, 1]]], -1)
    else:
        lam2 = torch.full((src.shape[0], 2), float("nan"))
    rgb0 = p[0]["rgb"]
    if cfg.photometric != "none":  # ours (EvidenceConfig.photometric): exposure aligned before delta_rgb
        rgb0 = align_colours(rgb0, p[1]["rgb"], (p[0]["alpha"][..., 0] > 0.5) & (p[1]["alpha"][..., 0] > 0.5),
                             cfg.photometric)
    d_rgb = (rgb0[y, x] - p[1]["rgb"][y, x]).abs().mean(-1)
    xy = torch.stack([x, y], -1).to(torch.float32) + 0.5
    a = extractor.sample(feats[0], xy, (H, W))
    b = extractor.sample(feats[1], xy, (H, W))
    d_feat = cosine_dissimilarity(a, b).to(d_rgb)
    tm, ti = frontmost_dominant(g0, g1, cam, pix, p[0]["dominant_id"], p[1]["dominant_id"])
    cpu = lambda v: v.detach().cpu()  # noqa: E731
    return RayTable(H, W, cpu(src).long(), cpu(model), cpu(flags).long(), cpu(pix).long(), cpu(lam2).float(),
                    cpu(d_rgb).float(), cpu(d_feat).float(), cpu(tm), cpu(ti))


def _covered(tm: Tensor, ti: Tensor, other_views: Sequence[Tensor], k: int) -> Tensor:
    """[Q] bool: the row's target primitive lies in at least ``k`` of the other capture's training views."""
    ok = torch.zeros(tm.shape[0], dtype=torch.bool)
    for t in (0, 1):
        sel = (tm == t) & (ti >= 0)
        ok[sel] = other_views[t][ti[sel]] >= k
    return ok


def _add(ev: Sequence[ModelEvidence], tm: Tensor, ti: Tensor, delta: Tensor, weight: Optional[Tensor]) -> None:
    for t in (0, 1):
        sel = tm == t
        if not bool(sel.any()):
            continue
        idx, dd = ti[sel], delta[sel]
        if weight is None:
            ev[t].count.index_add_(0, idx, torch.ones_like(dd))
            ev[t].delta_sum.index_add_(0, idx, dd)
        else:
            w = weight[sel]
            ev[t].plenoci_count.index_add_(0, idx, torch.ones_like(w))
            ev[t].wgeo_sum.index_add_(0, idx, w)
            ev[t].wgeo_delta_sum.index_add_(0, idx, w * dd)


def pool_evidence(tables: Sequence[RayTable], n0: int, n1: int, cfg: Optional[EvidenceConfig] = None,
                  tau2: Optional[float] = None, temperature: Optional[float] = None,
                  other_views: Optional[Sequence[Tensor]] = None) -> Evidence:
    """Per-primitive sums from ray tables (module docstring): edge rays into count / delta_sum, PlenoCI rays for
    (tau2, T) into plenoci_count / wgeo_sum / wgeo_delta_sum. tau2 and T default to the PlenoCI preset.
    ``other_views`` (per model [N_t] on the CPU, :func:`views_containing` of the other capture's training cameras)
    is needed when ``cfg.min_other_views`` > 0: rows whose target primitive has fewer are left out."""
    cfg = cfg or EvidenceConfig()
    k_min = int(cfg.min_other_views)
    if other_views is not None:
        if [int(v.shape[0]) for v in other_views] != [n0, n1]:
            raise ValueError(f"other_views has {[int(v.shape[0]) for v in other_views]} entries, the models "
                             f"{[n0, n1]} Gaussians")
    elif k_min > 0:
        raise ValueError(f"EvidenceConfig.min_other_views={k_min} needs each primitive's count of the other "
                         "capture's training views, and none was given (evidence.pt: re-run ns-plenoci-diff; "
                         "detect.diff_models: pass train_cams=(before views, after views); or set "
                         "EvidenceConfig(min_other_views=0), the paper's pooling)")
    if tau2 is None or temperature is None:
        pc = default_config()
        tau2 = pc.tau2 if tau2 is None else tau2
        temperature = pc.temperature if temperature is None else temperature
    ev = Evidence((ModelEvidence.zeros(n0), ModelEvidence.zeros(n1)))
    ev.settings = {"tau2": float(tau2), "temperature": float(temperature), "w_rgb": cfg.w_rgb, "w_feat": cfg.w_feat,
                   "rgb_error": cfg.rgb_error}
    for k, tab in enumerate(tables):
        delta = tab.delta(cfg.w_rgb, cfg.w_feat, cfg.rgb_error)
        er = tab.edge_rays(interior=cfg.interior_stride > 0)
        n_er = int(er.numel())
        if k_min > 0:  # ours (EvidenceConfig.min_other_views): only primitives the other capture saw
            seen = _covered(tab.target_model, tab.target_id, other_views, k_min)  # per row, for both ray kinds
            er = er[seen[er]]
        _add(ev.models, tab.target_model[er], tab.target_id[er], delta[er], None)
        ev.n_edge_rays += int(er.numel())
        view = {"view": k, "edge_rays": int(er.numel()), "mean_delta": float(delta[er].mean()) if er.numel() else 0.0}
        if k_min > 0:
            view["edge_rays_unseen_by_other"] = n_er - int(er.numel())
        if cfg.use_plenoci:
            pr, w = tab.plenoci_rays(tau2, temperature)
            if k_min > 0:
                keep = seen[pr]
                pr, w = pr[keep], w[keep]
            _add(ev.models, tab.target_model[pr], tab.target_id[pr], delta[pr], w)
            ev.n_plenoci_rays += int(pr.numel())
            view["plenoci_rays"] = int(pr.numel())
        ev.per_view.append(view)
    ev.rays = list(tables)
    ev.other_views = None if other_views is None else (other_views[0], other_views[1])
    return ev


def gather_evidence(g0: Gaussians, g1: Gaussians, sample_cams: Sequence[Camera], extractor,
                    cfg: Optional[EvidenceConfig] = None, plenoci_cfg: Optional[PlenoCIConfig] = None,
                    progress=None, other_views: Optional[Sequence[Tensor]] = None) -> Evidence:
    """Render both models at every sample view, collect the rays and pool them (module docstring);
    ``other_views``: :func:`pool_evidence`'s."""
    cfg = cfg or EvidenceConfig()
    pcfg = plenoci_cfg or default_config()
    tables: List[RayTable] = []
    t_render = t_feat = t_score = 0.0
    for k, cam in enumerate(sample_cams):
        t = time.time()
        p = render_pair(g0, g1, cam, cfg, pcfg)
        if g0.device.type == "cuda":
            torch.cuda.synchronize()
        t_render += time.time() - t
        t = time.time()
        f = [extractor.dense(q["rgb"]) for q in p]
        t_feat += time.time() - t
        t = time.time()
        tables.append(collect_rays(g0, g1, cam, p, f, extractor, cfg, pcfg))
        t_score += time.time() - t
        if progress is not None:
            progress(k + 1, len(sample_cams))
    t = time.time()
    ov = None if other_views is None else [v.detach().cpu().long() for v in other_views]
    ev = pool_evidence(tables, len(g0), len(g1), cfg, pcfg.tau2, pcfg.temperature, ov)
    ev.seconds = {"render_and_plenoci": t_render, "features": t_feat, "scoring": t_score + time.time() - t}
    return ev


def save_evidence(path: Path, ev: Evidence, g0: Gaussians, g1: Gaussians, cfg: EvidenceConfig,
                  pcfg: PlenoCIConfig, sample_views: Sequence[str] = (), gating_ids=None) -> None:
    """Write the ray tables and what gating needs (the ids gated on -- ``gating_ids`` when given, e.g. superpoints
    where the instance ids had collapsed, else the models' instance ids -- and opacities) to ``path``."""
    ids = [gating_ids[t] if gating_ids is not None and gating_ids[t] is not None else g.instance_ids
           for t, g in enumerate((g0, g1))]
    torch.save({
        "version": EVIDENCE_FILE_VERSION,
        "rays": [t.to_compact() for t in ev.rays],
        "sample_views": list(sample_views),
        "n_gaussians": [len(g0), len(g1)],
        "instance_ids": [None if i is None else i.detach().cpu().to(torch.int32) for i in ids],
        "instance_ids_are_model_ids": [g.instance_ids is not None and i is not None and i.shape == g.instance_ids.shape
                                       and bool((i.cpu() == g.instance_ids.cpu()).all()) for i, g in zip(ids, (g0, g1))],
        "opacity": [g.opacity().detach().cpu().reshape(-1).float() for g in (g0, g1)],
        "other_views": None if ev.other_views is None else [v.detach().cpu().to(torch.int32) for v in ev.other_views],
        "evidence_config": asdict(cfg),
        "plenoci_config": pcfg.to_dict(),
    }, path)


@dataclass
class SavedEvidence:
    """What :func:`save_evidence` wrote, read back."""

    tables: List[RayTable]
    sample_views: List[str]
    n_gaussians: Tuple[int, int]
    instance_ids: Tuple[Tensor, Tensor]
    opacity: Tuple[Tensor, Tensor]
    evidence_config: EvidenceConfig
    plenoci_config: Dict[str, Any]
    other_views: Optional[Tuple[Tensor, Tensor]] = None
    """Per model, each primitive's count of the other capture's training views (None in files before 2026-12-18)."""

    def pool(self, tau2: Optional[float] = None, temperature: Optional[float] = None,
             cfg: Optional[EvidenceConfig] = None) -> Evidence:
        """Per-primitive evidence for (tau2, T) -- defaults: the values the diff ran with."""
        return pool_evidence(self.tables, *self.n_gaussians, cfg or self.evidence_config,
                             self.plenoci_config["tau2"] if tau2 is None else tau2,
                             self.plenoci_config["temperature"] if temperature is None else temperature,
                             self.other_views)


def load_evidence(path: Path) -> SavedEvidence:
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no evidence file. It is written by ns-plenoci-diff (--method plenoci) since "
                                "2026-12-15; re-run the diff to get it.")
    d = torch.load(p, map_location="cpu", weights_only=False)
    if not isinstance(d, dict) or d.get("version") != EVIDENCE_FILE_VERSION:
        raise ValueError(f"{p}: not an evidence file of version {EVIDENCE_FILE_VERSION} (re-run ns-plenoci-diff)")
    return SavedEvidence([RayTable.from_compact(t) for t in d["rays"]], list(d["sample_views"]),
                         tuple(d["n_gaussians"]), tuple(None if i is None else i.long() for i in d["instance_ids"]),
                         tuple(d["opacity"]),
                         EvidenceConfig(**{"min_other_views": 0,  # files before 2026-12-18 were pooled without it
                                           **{k: v for k, v in d["evidence_config"].items() if k not in _RETIRED_KEYS}}),
                         dict(d["plenoci_config"]),
                         None if d.get("other_views") is None else tuple(v.long() for v in d["other_views"]))
