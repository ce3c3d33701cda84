"""PlenoCI (paper sec. 3.1.2-3.2, eq. 7-8 = eqn:struct_tensor_2d, eqn:struct_tensor_3d): the 5x5 plenoptic structure tensor over a local light field.

For a view k:

1. Render the view and a 3x3 camera array around it (same orientation, centres offset along the camera's right
   and up axes by ``baseline_px`` pixels of disparity at the median rendered depth D, i.e. a spacing of
   ``baseline_px * D / fx`` world units) with analytic derivatives dL [H,W,3,5] = [L_x, L_y, L_z, L_u, L_v].
2. Scale the spatial derivatives by D (sec. 3.2), so that all five are in colour per radian-equivalent.
3. Smooth: ``grad L* = omega_s (x) omega_d (x) grad L`` -- a Gaussian over the array positions (std
   ``sigma_s`` array steps, truncated to the array and renormalised) and over pixels (std ``sigma_d`` px).
4. Di Zenzo: sum the outer products over the colour channels, and aggregate with windows ``w_s`` over the array
   (std ``window_s`` steps) and ``w_d`` over pixels (std ``window_d`` px) into M at the centre view (eq. 8).
5. Eigenvalues lambda0 >= ... >= lambda4 of M per pixel. PlenoCI = (lambda2 >= tau2) AND Canny(rendered rgb);
   soft score ``e = sigmoid((lambda2 - tau2) / T)`` (sec. 4.2).

Units and invariances: derivatives are per radian and per (world unit / D), windows are in pixels and array
steps; a Lambertian surface gives rank <= 2 (its 2D surface parametrisation), so lambda2 stays near 0 on
texture edges, while occlusion edges (two depths in one window) and view-dependent colour (SH, origin-only
derivative) add a third direction. Rotating the world with the camera leaves the eigenvalues unchanged with the
default ("camera") tangent basis. The thresholds live in ``configs/plenoci.yaml`` and are fixed across scenes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
import torch
from torch import Tensor

from ..render import Camera, Gaussians, render
from ..resources import data_dir

DEFAULT_CONFIG_PATH = data_dir("configs") / "plenoci.yaml"


@dataclass
class PlenoCIConfig:
    """Hyperparameters of the PlenoCI feature (one preset for every scene; ``configs/plenoci.yaml``)."""

    array_size: int = 3
    """Cameras per side of the local light-field array (3 -> 3x3, as the paper)."""
    baseline_px: float = 1.0
    """Array spacing as pixels of disparity at the median rendered depth (spacing = baseline_px * D / fx)."""
    array_spacing: str = "median_depth"
    """'median_depth' (ours, default: the spacing above, per view) or 'fixed' (the paper, sec. 3.2: "a 3x3 camera
    array with fixed spacing" -- ``spacing`` world units for every view). Why ours is the default:
    configs/plenoci.yaml."""
    spacing: float = 0.02
    """Array spacing in world units with array_spacing = 'fixed' (the paper gives no value)."""
    sigma_s: float = 1.0
    """omega_s: std of the Gaussian smoothing of the derivatives over the array, in array steps."""
    sigma_d: float = 1.0
    """omega_d: std of the Gaussian smoothing of the derivatives over pixels (angular window), in pixels."""
    window_s: float = 1.0
    """w_s: std of the Gaussian aggregation of outer products over the array, in array steps."""
    window_d: float = 1.5
    """w_d: std of the Gaussian aggregation of outer products over pixels, in pixels."""
    tau2: float = 0.5
    """tau_2: threshold on the third eigenvalue lambda2 (colour^2 per rad^2)."""
    temperature: float = 0.1
    """T: temperature of the soft score e = sigmoid((lambda2 - tau2) / T)."""
    canny_low: int = 50
    """Canny lower hysteresis threshold on the 8-bit grey render."""
    canny_high: int = 120
    """Canny upper hysteresis threshold on the 8-bit grey render."""
    min_alpha: float = 0.5
    """Pixels with rendered alpha below this are not used for the median depth D."""
    tangent: str = "camera"
    """Direction-derivative basis: 'camera' (orientation independent) or 'angular' (paper's J_ang)."""
    backend: str = "auto"
    """Renderer backend: 'auto', 'torch' or 'cuda'."""

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_CONFIG_PATH) -> "PlenoCIConfig":
        import yaml

        p = Path(path)
        if not p.exists():
            raise FileNotFoundError(f"{p}: PlenoCI preset not found")
        data = yaml.safe_load(p.read_text()) or {}
        data = data.get("plenoci", data)
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"{p}: unknown PlenoCI keys {unknown}; valid keys: {sorted(names)}")
        return cls(**data)

    def to_dict(self) -> Dict:
        return asdict(self)


def default_config() -> PlenoCIConfig:
    """The global preset shipped in ``configs/plenoci.yaml`` (dataclass defaults if the file is absent)."""
    return PlenoCIConfig.from_yaml() if DEFAULT_CONFIG_PATH.exists() else PlenoCIConfig()


def _gauss1d(sigma: float, device, dtype) -> Tensor:
    r = max(1, int(math.ceil(3 * sigma)))
    x = torch.arange(-r, r + 1, device=device, dtype=dtype)
    k = torch.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def blur_pixels(x: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of [..., H, W, C] over H and W (reflect padding)."""
    if sigma <= 0:
        return x
    lead, (H, W, C) = x.shape[:-3], x.shape[-3:]
    y = x.reshape(-1, H, W, C).permute(0, 3, 1, 2).reshape(-1, 1, H, W)
    k = _gauss1d(sigma, x.device, x.dtype)
    r = k.shape[0] // 2
    mode = "reflect" if (H > r and W > r) else "replicate"
    y = torch.nn.functional.pad(y, (r, r, 0, 0), mode=mode)
    y = torch.nn.functional.conv2d(y, k.view(1, 1, 1, -1))
    y = torch.nn.functional.pad(y, (0, 0, r, r), mode=mode)
    y = torch.nn.functional.conv2d(y, k.view(1, 1, -1, 1))
    return y.reshape(-1, C, H, W).permute(0, 2, 3, 1).reshape(*lead, H, W, C)


def array_offsets(n: int) -> Tensor:
    """[n*n, 2] integer (a, b) array positions centred on 0, row-major."""
    r = torch.arange(n, dtype=torch.float64) - (n - 1) / 2
    a, b = torch.meshgrid(r, r, indexing="ij")
    return torch.stack([a.reshape(-1), b.reshape(-1)], -1)


def _array_weights(pos: Tensor, sigma: float) -> Tensor:
    """[K, K] row-normalised Gaussian weights between array positions (truncated to the array)."""
    d2 = ((pos[:, None, :] - pos[None, :, :]) ** 2).sum(-1)
    w = torch.exp(-0.5 * d2 / max(sigma, 1e-12) ** 2)
    return w / w.sum(1, keepdim=True)


def canny_edges(rgb: Tensor, low: int, high: int) -> Tensor:
    """[H,W] bool Canny edges (OpenCV) of an [H,W,3] render in [0,1]."""
    import cv2

    img = (rgb.detach().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
    gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    e = cv2.Canny(gray, int(low), int(high))
    return torch.from_numpy(e > 0).to(rgb.device)


def median_depth(out: Dict[str, Tensor], min_alpha: float) -> float:
    sel = out["alpha"][..., 0] >= min_alpha
    d = out["depth"][..., 0][sel]
    if d.numel() == 0:
        d = out["depth"][..., 0][out["alpha"][..., 0] > 0]
    if d.numel() == 0:
        raise ValueError("the view renders empty (alpha = 0 everywhere): no depth for the camera array")
    return float(d.median())


def structure_tensor(dLs: Tensor, pos: Tensor, config: PlenoCIConfig) -> Tensor:
    """M [H,W,5,5] at the centre view from derivatives dLs [K,H,W,3,5] of the K array cameras (eq. 8)."""
    K, H, W = dLs.shape[:3]
    # omega_s over the array, omega_d over pixels: grad L*
    Ws = _array_weights(pos, config.sigma_s).to(dLs)
    g = torch.einsum("kl,lhwcd->khwcd", Ws, dLs)
    g = blur_pixels(g.reshape(K, H, W, 15), config.sigma_d).reshape(K, H, W, 3, 5)
    # Di Zenzo: sum of outer products over colour channels, then w_s (centre row) and w_d
    ws = _array_weights(pos, config.window_s)[K // 2].to(dLs)  # weights of each camera seen from the centre
    outer = torch.einsum("k,khwci,khwcj->hwij", ws, g, g)
    return blur_pixels(outer.reshape(H, W, 25), config.window_d).reshape(H, W, 5, 5)


def eigenvalues_desc(M: Tensor, chunk: int = 1 << 16) -> Tensor:
    """[...,5] eigenvalues (descending, clamped at 0) of symmetric [...,5,5], in float64, in chunks (the batched
    CUDA solver's workspace grows with the batch: one 1280x720 view at once asked for 477 GB on an H100)."""
    flat = M.reshape(-1, 5, 5)
    out = torch.empty(flat.shape[0], 5, dtype=M.dtype, device=M.device)
    for s in range(0, flat.shape[0], chunk):
        out[s:s + chunk] = torch.linalg.eigvalsh(flat[s:s + chunk].to(torch.float64)).flip(-1).clamp_min(0).to(M.dtype)
    return out.reshape(M.shape[:-1])


def plenoci(gaussians: Gaussians, camera: Camera, config: Optional[PlenoCIConfig] = None, *,
            return_renders: bool = False) -> Dict[str, Tensor]:
    """PlenoCI of one view.

    Returns ``eigenvalues [H,W,5]`` (descending), ``lambda2 [H,W]``, ``edges [H,W]`` bool (Canny on the render),
    ``mask [H,W]`` bool (lambda2 >= tau2 AND edges), ``e [H,W]`` (soft score), ``rgb [H,W,3]``, ``depth
    [H,W,1]``, ``alpha [H,W,1]`` and ``dominant_id [H,W]`` of the centre view, ``median_depth`` (0-dim); with ``return_renders`` also ``dL [K,H,W,3,5]``.
    """
    cfg = config or default_config()
    if cfg.array_size < 1 or cfg.array_size % 2 == 0:
        raise ValueError(f"array_size must be odd and >= 1, got {cfg.array_size}")
    kw = dict(derivatives=True, backend=cfg.backend, tangent=cfg.tangent)
    centre = render(gaussians, camera, **kw)
    D = median_depth(centre, cfg.min_alpha)
    pos = array_offsets(cfg.array_size)
    if cfg.array_spacing not in ("median_depth", "fixed"):
        raise ValueError(f"array_spacing must be 'median_depth' or 'fixed', got {cfg.array_spacing!r}")
    spacing = cfg.baseline_px * D / camera.fx if cfg.array_spacing == "median_depth" else cfg.spacing
    right, up = camera.c2w[:3, 0], camera.c2w[:3, 1]
    dLs: List[Tensor] = []
    for a, b in pos.tolist():
        if a == 0 and b == 0:
            dL = centre["dL"]
        else:
            off = (a * spacing) * right + (b * spacing) * up
            dL = render(gaussians, camera.translated(off), **kw)["dL"]
        dL = dL.clone()
        dL[..., :3] = dL[..., :3] * D  # spatial derivatives scaled by the median depth (sec. 3.2)
        dLs.append(dL)
    dLs_t = torch.stack(dLs)
    M = structure_tensor(dLs_t, pos, cfg)
    ev = eigenvalues_desc(M)
    lam2 = ev[..., 2]
    edges = canny_edges(centre["rgb"], cfg.canny_low, cfg.canny_high)
    out = {
        "eigenvalues": ev,
        "lambda2": lam2,
        "edges": edges,
        "mask": (lam2 >= cfg.tau2) & edges,
        "e": torch.sigmoid((lam2 - cfg.tau2) / cfg.temperature),
        "rgb": centre["rgb"],
        "depth": centre["depth"],
        "alpha": centre["alpha"],
        "dominant_id": centre["dominant_id"],
        "median_depth": torch.tensor(D),
    }
    if return_renders:
        out["dL"] = dLs_t
    return out
