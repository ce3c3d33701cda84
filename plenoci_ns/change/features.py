"""Dense image features for the feature term of the per-ray change score (paper sec. 4.1).

The per-ray change (paper eq. 10, ``eqn:generalising_ray_change``) is ``delta = w_rgb * delta_rgb + w_feat * delta_feat`` with ``w_rgb = w_feat = 0.5``, where ``delta_feat``
is the cosine dissimilarity between the feature embeddings of the two renders at the ray's pixel. The paper uses
DINOv2 patch features (following MV3DCD / OSCD). This module provides them, plus a weight-free fallback:

* ``"dinov2"``: ``transformers.Dinov2Model`` (or ``Dinov2WithRegistersModel``) loaded with ``local_files_only=True``
  from a local directory or the local Hugging Face cache (nothing is downloaded). The render is resized (keeping the
  aspect ratio) so that both sides are multiples of the patch size 14 with the longer side near
  :attr:`FeatureConfig.long_side`, normalised with the ImageNet mean/std, and the last layer's patch tokens (CLS and
  register tokens dropped) form an ``[h, w, C]`` grid, L2-normalised per cell.
* ``"fallback"`` (:data:`FALLBACK_NAME`): a deterministic, illumination-robust descriptor needing no weights, on the
  same patch grid: for a window of two cells around each cell, (a) the 7x7 average-pooled grey patch made zero-mean
  and unit-norm (normalised cross-correlation: exactly invariant to a global gain and offset of brightness) and
  (b) a 2x2 x 8 signed gradient-orientation histogram (HOG/SIFT-like: gradients ignore offsets, L2 normalisation
  with 0.2 clipping ignores gains), and (c) the grey-world normalised log-chromaticity of the window's mean colour
  (a repainted object of similar brightness is invisible to (a) and (b); chromaticity ignores intensity, grey-world
  normalisation a global tint). Both parts are scaled by a contrast confidence ``s = sigma / (sigma + eps)`` and a
  constant ``1 - s`` is appended, so flat (textureless) cells compare as equal instead of as amplified noise;
  ``s`` is the one part that moves with a gain (measured on smooth random textures at 448x336: brightness
  ``0.6 x + 0.15`` changes the descriptor by a mean cosine dissimilarity of 0.002-0.007, a texture change by
  0.6-0.75, grey noise of 2/255 on a flat image by 0.04; ``tests/test_change_features.py``).
  Parts (a) and (b) see structure (texture, edges, shading pattern); part (c) sees colour, so a repaint that keeps
  the grey pattern changes the descriptor too (``fallback_chroma_weight=0`` gives the grey-only descriptor, which
  leaves colour to ``delta_rgb``).
* ``"auto"``: DINOv2 when its weights are found locally, else the fallback, with one WARNING line saying which and
  why (the full how-to is in :attr:`FeatureExtractor.fallback_reason`, report.json and the README).

Everything is deterministic (eval mode, no dropout, no random ops) and runs on CPU or CUDA.
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

from ..devices import resolve_device as _resolve_device

log = logging.getLogger(__name__)

#: ImageNet normalisation used by DINOv2 (``BitImageProcessor`` of facebook/dinov2-*).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: Name of the weight-free descriptor's grey part (zero-mean unit-norm grey patches + gradient-orientation histograms)
#: and of the whole descriptor, with its colour part.
FALLBACK_GREY_NAME = "zncc7x7+hog2x2x8"
FALLBACK_NAME = FALLBACK_GREY_NAME + "+chroma3"
RANDOM_INIT_NAME = "random-init dinov2 (plumbing test only)"


class FeatureBackendError(RuntimeError):
    """A feature backend cannot be used; the message says why and how to fix it."""


@dataclass
class FeatureConfig:
    """Which dense features feed ``delta_feat`` of the per-ray change score (paper eq. 10)."""

    backend: str = "auto"
    """"dinov2" (error when its weights are not found locally), "fallback" (weight-free descriptor), or "auto"
    (dinov2 when its weights are found locally, else the fallback, with a warning saying which and why)."""
    dinov2_model: str = "facebook/dinov2-small"
    """A local directory (config.json + weights, e.g. from save_pretrained) or a Hugging Face hub id, which is
    looked up ONLY in the local cache (HF_HOME / HF_HUB_CACHE; local_files_only=True): nothing is downloaded."""
    device: str = "auto"
    """"auto" (cuda when available, else cpu), or a torch device string."""
    long_side: int = 448
    """Longer image side (pixels) the render is resized to before feature extraction, rounded so that both sides
    are multiples of the patch size (14); the grid is then ~long_side/14 cells across. 0: keep the render's own size
    (rounded to multiples of 14)."""
    patch_size: int = 14
    """Cell size of the fallback grid (pixels at the resized resolution). The DINOv2 grid uses the model's own
    patch size (14 for every released DINOv2)."""
    fallback_contrast_eps: float = 0.01
    """Fallback: grey-level RMS contrast (in [0, 1] units) at which a cell's texture counts half; flatter cells tend
    to the common 'flat' descriptor, so sensor-level noise on a blank wall is not amplified into a change."""
    fallback_chroma_weight: float = 4.0
    """Fallback: weight of the colour part (grey-world normalised log-chromaticity of the cell's window). The texture
    part is grey-level only, so without it a repainted object of similar brightness is nearly invisible; grey-world
    normalisation cancels a global illuminant tint and chromaticity cancels intensity (shading, exposure).
    0 gives the grey-only descriptor (``zncc7x7+hog2x2x8``). 4 since 2026-12-18, chosen on the seed-2026 suite's
    calib split alone (three CPU model scales, global preset unchanged): mean mIoU 0.700 -> 0.758 over its 27 change
    pairs against 1, FPR 0 on its 9 no-change / relit pairs (edge rays on repainted flats and retextured objects next
    to unit-norm structure parts: weight 1 gave them a dissimilarity of ~0.06; BENCHMARKS.md "Colour weight of the
    fallback features"). On the synthetic tint of tests/test_change_features.py it still moves the descriptor by a
    mean dissimilarity of 0.0015."""


resolve_device = _resolve_device  # re-exported: the package's one device resolution (plenoci_ns.devices)


def grid_size(hw: Sequence[int], long_side: int, patch: int) -> Tuple[int, int]:
    """Resized input size ``(H', W')``: aspect kept, longer side ~``long_side`` (native size if 0), both multiples of
    ``patch`` and at least one patch. The feature grid is ``(H' / patch, W' / patch)``."""
    H, W = int(hw[0]), int(hw[1])
    s = (long_side / max(H, W)) if long_side and long_side > 0 else 1.0
    return (max(1, round(H * s / patch)) * patch, max(1, round(W * s / patch)) * patch)


def cosine_dissimilarity(a: Tensor, b: Tensor, dim: int = -1, eps: float = 1e-8) -> Tensor:
    """``delta_feat`` of paper eq. 10: ``1 - cos(a, b)`` along ``dim``, clamped to ``[0, 1]``.

    ``a, b [..., C]`` (broadcastable; need not be normalised) -> ``[...]``. 0 for parallel vectors, 1 for
    orthogonal ones; anti-parallel vectors (cos < 0, 1 - cos up to 2) are clamped to 1 ("completely different"), so
    that with ``delta_rgb`` (mean absolute RGB error) in ``[0, 1]`` the combined ``delta`` also stays in ``[0, 1]``.
    A zero vector has cosine 0 with anything (dissimilarity 1).
    """
    cos = F.cosine_similarity(a, b, dim=dim, eps=eps)
    return (1.0 - cos).clamp(0.0, 1.0)


def _as_bchw(rgb: Tensor) -> Tuple[Tensor, bool]:
    """``[H, W, 3]`` or ``[B, H, W, 3]`` -> ``[B, 3, H, W]`` float32 in [0, 1]; the flag says whether it was batched."""
    if not isinstance(rgb, Tensor):
        raise TypeError(f"dense(): expected a torch.Tensor [H, W, 3] in [0, 1], got {type(rgb).__name__}")
    batched = rgb.ndim == 4
    if rgb.ndim not in (3, 4) or rgb.shape[-1] != 3:
        raise ValueError(f"dense(): rgb must be [H, W, 3] or [B, H, W, 3] (RGB in [0, 1]), got shape {tuple(rgb.shape)}")
    x = rgb if batched else rgb[None]
    return x.permute(0, 3, 1, 2).to(torch.float32).clamp(0.0, 1.0), batched


def _resize(x: Tensor, hw: Tuple[int, int]) -> Tensor:
    """Bilinear resize of ``[B, C, H, W]`` (antialiased when shrinking)."""
    if tuple(x.shape[-2:]) == tuple(hw):
        return x
    shrink = hw[0] < x.shape[-2] or hw[1] < x.shape[-1]
    return F.interpolate(x, size=hw, mode="bilinear", align_corners=False, antialias=shrink)


# --------------------------------------------------------------------------------------------------------------
# Fallback descriptor
# --------------------------------------------------------------------------------------------------------------


def fallback_descriptor(x: Tensor, cell: int = 14, contrast_eps: float = 0.01, bins: int = 8, zncc: int = 7,
                        chroma_weight: float = 1.0) -> Tensor:
    """The weight-free descriptor ``FALLBACK_NAME`` on a ``cell``-pixel grid.

    ``x [B, 3, H, W]`` RGB in [0, 1] with ``H, W`` multiples of ``cell`` -> ``[B, H/cell, W/cell, D]``, unit norm,
    ``D = zncc^2 + 4 * bins + 1 + 3`` (85 by default). Each cell is described by the window of ``2 * cell`` pixels
    centred on it (borders replicated):

    * ``z``: the grey window average-pooled to ``zncc x zncc``, minus its mean, divided by its norm (invariant to
      ``grey -> a * grey + b`` for ``a > 0``);
    * ``h``: magnitude-weighted histograms of signed gradient orientation (``bins`` bins, linear soft binning) over
      the window's 2x2 sub-windows of ``cell`` pixels, L2-normalised, clipped at 0.2, renormalised (SIFT);
    * ``s = sigma / (sigma + contrast_eps)`` with ``sigma`` the RMS deviation of the pooled patch;
    * ``c``: colour, ``log(q / q_img)`` with ``q = rgb_w / sum(rgb_w)`` the chromaticity of the window's mean colour
      and ``q_img`` that of the whole image (grey-world: a global illuminant tint cancels; chromaticity cancels
      intensity), times ``b / (b + 0.05)`` (``b`` the window's mean grey: chromaticity of near-black is noise);
    * descriptor ``normalize([s z / sqrt 2, s h / sqrt 2, 1 - s, chroma_weight * c])``.
    """
    B, _, H, W = x.shape
    if H % cell or W % cell:
        raise ValueError(f"fallback_descriptor: image {H}x{W} is not a multiple of the cell size {cell}")
    h, w = H // cell, W // cell
    grey = (0.299 * x[:, 0:1] + 0.587 * x[:, 1:2] + 0.114 * x[:, 2:3])  # [B,1,H,W], ITU-R BT.601 luma
    pad = cell // 2
    win = 2 * cell
    gp = F.pad(grey, (pad, win - cell - pad, pad, win - cell - pad), mode="replicate")
    # (a) zero-mean unit-norm pooled grey patch (normalised cross-correlation)
    cols = F.unfold(gp, kernel_size=win, stride=cell)  # [B, win*win, h*w]
    L = cols.shape[-1]
    patches = cols.transpose(1, 2).reshape(B * L, 1, win, win)
    p = F.adaptive_avg_pool2d(patches, zncc).reshape(B, L, zncc * zncc)
    z = p - p.mean(-1, keepdim=True)
    znorm = z.norm(dim=-1, keepdim=True)
    sigma = znorm / math.sqrt(zncc * zncc)
    z = z / znorm.clamp_min(1e-12)
    # (b) signed gradient-orientation histograms on 2x2 sub-windows of `cell` pixels
    g1 = F.pad(grey, (1, 1, 1, 1), mode="replicate")
    gx = 0.5 * (g1[..., 1:-1, 2:] - g1[..., 1:-1, :-2])
    gy = 0.5 * (g1[..., 2:, 1:-1] - g1[..., :-2, 1:-1])
    mag = torch.sqrt(gx * gx + gy * gy)[:, 0]  # [B,H,W]
    pos = (torch.atan2(gy, gx) / (2 * math.pi) * bins) % bins  # [B,1,H,W] in [0, bins)
    centres = torch.arange(bins, device=x.device, dtype=x.dtype).view(1, bins, 1, 1)
    dist = (pos - centres).abs()
    dist = torch.minimum(dist, bins - dist)  # circular distance to each bin centre
    hist = (1.0 - dist).clamp_min(0.0) * mag[:, None]  # [B,bins,H,W]: linear soft binning into the two nearest bins
    hp = F.pad(hist, (pad, cell - pad, pad, cell - pad), mode="replicate")
    S = F.avg_pool2d(hp, kernel_size=cell, stride=cell)  # [B,bins,h+1,w+1]: cells of the grid shifted by cell/2
    hh = torch.cat([S[:, :, :-1, :-1], S[:, :, :-1, 1:], S[:, :, 1:, :-1], S[:, :, 1:, 1:]], 1)  # [B,4*bins,h,w]
    hh = hh.permute(0, 2, 3, 1).reshape(B, L, 4 * bins)
    hh = hh / hh.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    hh = hh.clamp(max=0.2)
    hh = hh / hh.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    s = sigma / (sigma + contrast_eps)
    d = torch.cat([s * z / math.sqrt(2.0), s * hh / math.sqrt(2.0), 1.0 - s], -1)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    # (c) grey-world normalised log-chromaticity of the window's mean colour
    xp = F.pad(x, (pad, win - cell - pad, pad, win - cell - pad), mode="replicate")
    mean_rgb = F.avg_pool2d(xp, kernel_size=win, stride=cell).permute(0, 2, 3, 1).reshape(B, L, 3)
    eps_c = 1e-3
    q = (mean_rgb + eps_c) / (mean_rgb.sum(-1, keepdim=True) + 3 * eps_c)
    img_rgb = x.mean(dim=(2, 3))[:, None, :]  # [B,1,3]
    q_img = (img_rgb + eps_c) / (img_rgb.sum(-1, keepdim=True) + 3 * eps_c)
    bright = cols.mean(1).reshape(B, L, 1)  # the window's mean grey (luma), from the windows unfolded for (a)
    c = torch.log(q / q_img) * (bright / (bright + 0.05))
    d = torch.cat([d, chroma_weight * c], -1)
    d = d / d.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return d.reshape(B, h, w, -1)


# --------------------------------------------------------------------------------------------------------------
# DINOv2 loading
# --------------------------------------------------------------------------------------------------------------


def _hf_cache_dir() -> str:
    """The Hugging Face hub cache, read from the environment at call time: HF_HUB_CACHE, else HF_HOME/hub, else
    huggingface_hub's default (~/.cache/huggingface/hub)."""
    if os.environ.get("HF_HUB_CACHE"):
        return os.path.expanduser(os.environ["HF_HUB_CACHE"])
    if os.environ.get("HF_HOME"):
        return os.path.join(os.path.expanduser(os.environ["HF_HOME"]), "hub")
    try:
        from huggingface_hub import constants  # lazy: only when DINOv2 is asked for (slow import)

        return str(constants.HF_HUB_CACHE)
    except Exception:  # pragma: no cover - huggingface_hub always comes with transformers
        return os.path.expanduser("~/.cache/huggingface/hub")


def _how_to_provide(name: str) -> str:
    hub = name if (name.count("/") == 1 and not name.startswith((".", "/", "~")) and not Path(name).exists()) \
        else "facebook/dinov2-small"
    return (
        "DINOv2 weights cannot be downloaded on this machine. Provide them either as a local directory with config.json "
        f"and model.safetensors (on a machine with internet: `hf download {hub} --local-dir DIR`, or "
        f"`Dinov2Model.from_pretrained('{hub}').save_pretrained(DIR)`; copy DIR here) and set dinov2_model=DIR, or as "
        f"a Hugging Face cache: copy models--{hub.replace('/', '--')} into the hub cache {_hf_cache_dir()} (set HF_HOME "
        "to the folder that holds hub/, or HF_HUB_CACHE), then use the hub id. Or choose backend='fallback' (or 'auto')"
    )


def _local_checkpoint(name_or_dir: str) -> str:
    """A local directory holding the checkpoint: ``name_or_dir`` itself, or the hub id's snapshot in the local HF
    cache (found by :func:`huggingface_hub.try_to_load_from_cache`, which reads files only: ``from_pretrained`` with
    a hub id and ``local_files_only=True`` still makes a network request in huggingface_hub 1.x, for its user-agent
    registry). Raises :class:`FeatureBackendError` when there is none."""
    p = Path(name_or_dir).expanduser()
    if p.is_dir():
        return str(p)
    if name_or_dir.startswith((".", "/", "~")) or name_or_dir.count("/") > 1:
        raise FeatureBackendError(f"DINOv2 model directory {p} not found. {_how_to_provide(name_or_dir)}")
    try:
        from huggingface_hub import try_to_load_from_cache  # lazy: as above

        hit = try_to_load_from_cache(name_or_dir, "config.json", cache_dir=_hf_cache_dir())
    except Exception as e:  # invalid repo id, unreadable cache
        raise FeatureBackendError(
            f"DINOv2 weights {name_or_dir!r}: not a directory, and not a valid Hugging Face hub id in the local cache "
            f"({type(e).__name__}: {e}). {_how_to_provide(name_or_dir)}"
        ) from e
    if not isinstance(hit, str):
        raise FeatureBackendError(
            f"DINOv2 weights {name_or_dir!r} not found locally: not a directory, and not in the Hugging Face cache "
            f"{_hf_cache_dir()}. {_how_to_provide(name_or_dir)}"
        )
    return str(Path(hit).parent)


def load_dinov2(name_or_dir: str, device: torch.device) -> torch.nn.Module:
    """``Dinov2Model`` (or ``Dinov2WithRegistersModel``) from a local directory or the local HF cache, in eval mode.

    Never downloads (``local_files_only=True``). Raises :class:`FeatureBackendError` saying why and how to provide
    the weights.
    """
    try:
        import transformers  # lazy: seconds to import, only when DINOv2 is asked for
        from transformers import AutoConfig, Dinov2Model
    except ImportError as e:
        raise FeatureBackendError(
            f"the dinov2 backend needs the `transformers` package ({e}); install it with `pip install transformers`, "
            "or use backend='fallback'"
        ) from e
    src = _local_checkpoint(name_or_dir)
    try:
        cfg = AutoConfig.from_pretrained(src, local_files_only=True)
        if getattr(cfg, "model_type", "") == "dinov2_with_registers":
            cls = transformers.Dinov2WithRegistersModel
        elif getattr(cfg, "model_type", "") == "dinov2":
            cls = Dinov2Model
        else:
            raise FeatureBackendError(
                f"{src}: model_type {getattr(cfg, 'model_type', None)!r} is not a DINOv2 model "
                "(expected 'dinov2' or 'dinov2_with_registers'); point dinov2_model at a DINOv2 checkpoint"
            )
        model = cls.from_pretrained(src, local_files_only=True)
    except FeatureBackendError:
        raise
    except Exception as e:  # OSError (not in the cache), ValueError, corrupt files, ...
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise FeatureBackendError(
            f"DINOv2 weights {name_or_dir!r} could not be loaded from {src} ({type(e).__name__}: {first[:300]}); "
            f"the directory needs config.json and model.safetensors (or pytorch_model.bin). {_how_to_provide(name_or_dir)}"
        ) from e
    return model.to(device).eval()


# --------------------------------------------------------------------------------------------------------------
# The extractor
# --------------------------------------------------------------------------------------------------------------


class FeatureExtractor:
    """Dense, L2-normalised patch features of a render, and their bilinear sampling at ray pixels.

    ``FeatureExtractor(cfg)`` picks the backend per :class:`FeatureConfig`; ``FeatureExtractor(cfg, model=m)`` uses
    the given DINOv2 module (e.g. one built from a ``Dinov2Config`` with random weights, for plumbing tests).
    Attributes: ``name`` (``"dinov2:<model>"``, ``"fallback:zncc7x7+hog2x2x8+chroma3"`` or
    ``"random-init dinov2 (plumbing test only)"``), ``backend`` ("dinov2" / "fallback"), ``fallback_reason`` (why
    "auto" fell back, else None), ``device``, ``patch_size``.
    """

    def __init__(self, cfg: Optional[FeatureConfig] = None, *, model: Optional[torch.nn.Module] = None):
        self.cfg = cfg = cfg or FeatureConfig()
        if cfg.backend not in ("auto", "dinov2", "fallback"):
            raise ValueError(f"FeatureConfig.backend must be 'auto', 'dinov2' or 'fallback', got {cfg.backend!r}")
        self.device = resolve_device(cfg.device)
        self.model: Optional[torch.nn.Module] = None
        self.fallback_reason: Optional[str] = None
        if model is not None:
            self.model = model.to(self.device).eval()
            src = getattr(getattr(model, "config", None), "_name_or_path", "") or ""
            self.name = f"dinov2:{src}" if src else RANDOM_INIT_NAME
        elif cfg.backend in ("dinov2", "auto"):
            try:
                self.model = load_dinov2(cfg.dinov2_model, self.device)
                self.name = f"dinov2:{cfg.dinov2_model}"
            except FeatureBackendError as e:
                if cfg.backend == "dinov2":
                    raise
                self.fallback_reason = str(e)
                log.warning("features: DINOv2 is unavailable (%s); using the weight-free fallback:%s (README, 'DINOv2 "
                            "weights', says how to provide them)", str(e).split(". ")[0], FALLBACK_NAME)
        if self.model is None:
            self.backend = "fallback"
            w = self.cfg.fallback_chroma_weight
            self.name = (f"fallback:{FALLBACK_GREY_NAME}" if w == 0 else
                         f"fallback:{FALLBACK_NAME}" + ("" if w == 1 else f"x{w:g}"))
            self.patch_size = int(cfg.patch_size)
        else:
            self.backend = "dinov2"
            self.patch_size = int(getattr(self.model.config, "patch_size", 14))
            p = next(self.model.parameters())
            self._dtype = p.dtype
            self._mean = torch.tensor(IMAGENET_MEAN, device=self.device, dtype=torch.float32).view(1, 3, 1, 1)
            self._std = torch.tensor(IMAGENET_STD, device=self.device, dtype=torch.float32).view(1, 3, 1, 1)

    def describe(self) -> dict:
        """What report.json should record about the feature backend."""
        return {"name": self.name, "backend": self.backend, "device": str(self.device), "patch_size": self.patch_size,
                "long_side": self.cfg.long_side, "fallback_reason": self.fallback_reason}

    def input_size(self, hw: Sequence[int]) -> Tuple[int, int]:
        """Resized input ``(H', W')`` for an ``hw`` render; the grid is ``(H'/patch, W'/patch)``."""
        return grid_size(hw, self.cfg.long_side, self.patch_size)

    @torch.no_grad()
    def dense(self, rgb: Tensor) -> Tensor:
        """``rgb [H, W, 3]`` (or ``[B, H, W, 3]``) in [0, 1] -> ``[h, w, C]`` (or ``[B, h, w, C]``) float32 features
        on :attr:`device`, unit L2 norm per cell; ``(h, w) = input_size((H, W)) / patch_size``. Cell ``(i, j)``
        covers rows ``[i H/h, (i+1) H/h)`` and columns ``[j W/w, (j+1) W/w)`` of the render."""
        x, batched = _as_bchw(rgb)
        x = _resize(x.to(self.device), self.input_size(x.shape[-2:]))
        if self.backend == "fallback":
            f = fallback_descriptor(x, self.patch_size, self.cfg.fallback_contrast_eps,
                                    chroma_weight=self.cfg.fallback_chroma_weight)
        else:
            f = self._dinov2(x)
        return f if batched else f[0]

    def _dinov2(self, x: Tensor) -> Tensor:
        B, _, Hp, Wp = x.shape
        h, w = Hp // self.patch_size, Wp // self.patch_size
        pix = ((x - self._mean) / self._std).to(self._dtype)
        tok = self.model(pixel_values=pix).last_hidden_state  # [B, 1 + registers + h*w, C], final layernorm applied
        n_special = tok.shape[1] - h * w
        if n_special < 1:
            raise RuntimeError(f"DINOv2 returned {tok.shape[1]} tokens for a {h}x{w} patch grid")
        f = tok[:, n_special:].float().reshape(B, h, w, -1)  # CLS and register tokens come first
        return F.normalize(f, dim=-1)

    @staticmethod
    def sample(feats: Tensor, pix_xy: Tensor, image_hw: Sequence[int]) -> Tensor:
        """Bilinear features at ray pixels. ``feats [h, w, C]`` from :meth:`dense`; ``pix_xy [Q, 2]`` continuous
        pixel coordinates ``(x, y)`` of the ``image_hw = (H, W)`` render with the image corner at ``(0, 0)`` and pixel
        ``(col, row)``'s centre at ``(col + 0.5, row + 0.5)`` (pass integer indices + 0.5 to sample at pixel
        centres) -> ``[Q, C]`` on ``feats.device``, renormalised to unit length. Cell centres sit at
        ``(j + 0.5) W / w``; beyond the outermost centres the border cell is used."""
        if feats.ndim != 3:
            raise ValueError(f"sample(): feats must be [h, w, C] from dense(), got shape {tuple(feats.shape)}")
        if pix_xy.ndim != 2 or pix_xy.shape[-1] != 2:
            raise ValueError(f"sample(): pix_xy must be [Q, 2] (x, y) pixel coordinates, got {tuple(pix_xy.shape)}")
        H, W = float(image_hw[0]), float(image_hw[1])
        xy = pix_xy.to(device=feats.device, dtype=torch.float32)
        grid = torch.stack([2.0 * xy[:, 0] / W - 1.0, 2.0 * xy[:, 1] / H - 1.0], -1).view(1, 1, -1, 2)
        out = F.grid_sample(feats.float().permute(2, 0, 1)[None], grid, mode="bilinear", padding_mode="border",
                            align_corners=False)  # [1, C, 1, Q]
        return F.normalize(out[0, :, 0].t(), dim=-1)
