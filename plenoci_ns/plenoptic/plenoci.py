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

import cv2
import numpy as np
import torch
import yaml
from torch import Tensor

from ..render import Camera, Gaussians, render
from ..render import cuda as _cuda
from ..render.cuda import render_cuda_batch
from ..resources import data_dir
from .eig import eigvalsh5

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
    culling: str = "gsplat"
    """Which Gaussians each pixel sees: 'gsplat' (gsplat 1.5.3's 3DGUT culling and tile lists, what plenoci-splat
    trains with: on CUDA gsplat's own projection and lists, on CPU their PyTorch emulation) or 'exact' (every pair
    that can reach alpha >= 1/255; see ``plenoci_ns.render.render``)."""

    @classmethod
    def from_yaml(cls, path: str | Path = DEFAULT_CONFIG_PATH) -> "PlenoCIConfig":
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


def _cuda_ops(x: Tensor):
    """The plenoci CUDA extension's wrappers for float32 CUDA tensors when it is available, else None."""
    if x.device.type != "cuda" or x.dtype != torch.float32:
        return None
    return _cuda if _cuda.available() else None


def blur_pixels(x: Tensor, sigma: float) -> Tensor:
    """Separable Gaussian blur of [..., H, W, C] over H and W (reflect padding; replicate for images smaller than
    the kernel). float32 CUDA tensors take the channels-last kernel (``cuda.blur_channels_last_cuda``), the same
    taps and padding without the permutes."""
    if sigma <= 0:
        return x
    lead, (H, W, C) = x.shape[:-3], x.shape[-3:]
    k = _gauss1d(sigma, x.device, x.dtype)
    r = k.shape[0] // 2
    mode = "reflect" if (H > r and W > r) else "replicate"
    ops = _cuda_ops(x)
    if ops is not None:
        return ops.blur_channels_last_cuda(x.reshape(-1, H, W, C), k, reflect=mode == "reflect").reshape(x.shape)
    y = x.reshape(-1, H, W, C).permute(0, 3, 1, 2).reshape(-1, 1, H, W)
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
    img = (rgb.detach().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
    gray = cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY)
    e = cv2.Canny(gray, int(low), int(high))
    return torch.from_numpy(e > 0).to(rgb.device)


def median_depth_tensor(out: Dict[str, Tensor], min_alpha: float) -> Tensor:
    """0-dim median rendered depth over pixels with alpha >= ``min_alpha`` (all covered pixels if none), on the
    render's device without host synchronisation; NaN when the view renders empty (checked by the caller)."""
    alpha, depth = out["alpha"][..., 0], out["depth"][..., 0]
    nan = torch.full_like(depth, float("nan"))
    d_sel = torch.nanmedian(torch.where(alpha >= min_alpha, depth, nan))
    d_any = torch.nanmedian(torch.where(alpha > 0, depth, nan))
    return torch.where(torch.isnan(d_sel), d_any, d_sel)


def median_depth(out: Dict[str, Tensor], min_alpha: float) -> float:
    D = float(median_depth_tensor(out, min_alpha))
    if math.isnan(D):
        raise ValueError("the view renders empty (alpha = 0 everywhere): no depth for the camera array")
    return D


def _uses_cuda(gaussians: Gaussians, backend: str) -> bool:
    """Whether ``render(..., backend=backend)`` takes the CUDA kernel for these Gaussians (``render``'s rule)."""
    if backend == "cuda":
        return True
    if backend != "auto" or gaussians.device.type != "cuda" or gaussians.dtype != torch.float32:
        return False
    return _cuda.available()


def render_array_derivatives(gaussians: Gaussians, cameras: List[Camera], config: PlenoCIConfig) -> Tensor:
    """dL [K,H,W,3,5] of K cameras of one size: on CUDA one pre-pass and one kernel launch for all of them
    (``render_cuda_batch``), else one reference render each."""
    if _uses_cuda(gaussians, config.backend):
        return render_cuda_batch(gaussians, cameras, derivatives=True, tangent=config.tangent, culling=config.culling,
                                 return_basis=False)["dL"]
    return torch.stack([render(gaussians, c, derivatives=True, backend=config.backend, tangent=config.tangent,
                               culling=config.culling)["dL"] for c in cameras])


def structure_tensor(dLs: Tensor, pos: Tensor, config: PlenoCIConfig) -> Tensor:
    """M [H,W,5,5] at the centre view from derivatives dLs [K,H,W,3,5] of the K array cameras (eq. 8)."""
    K, H, W = dLs.shape[:3]
    # omega_s over the array, omega_d over pixels: grad L*
    Ws = _array_weights(pos, config.sigma_s).to(dLs)
    g = (Ws @ dLs.reshape(K, -1)).reshape(K, H, W, 15)  # sum_l Ws[k,l] dL_l (one matrix product)
    g = blur_pixels(g, config.sigma_d).reshape(K, H, W, 3, 5)
    # Di Zenzo: sum of outer products over colour channels, then w_s (centre row) and w_d
    ws = _array_weights(pos, config.window_s)[K // 2].to(dLs)  # weights of each camera seen from the centre
    ops = _cuda_ops(g)
    if ops is not None:  # fused: one pass over g, no [K,H,W,3,5,5] intermediate
        outer = ops.structure_outer_cuda(g, ws).reshape(H, W, 5, 5)
    else:
        outer = torch.einsum("k,khwci,khwcj->hwij", ws, g, g)
    return blur_pixels(outer.reshape(H, W, 25), config.window_d).reshape(H, W, 5, 5)


def eigenvalues_desc(M: Tensor) -> Tensor:
    """[...,5] eigenvalues (descending, clamped at 0) of symmetric [...,5,5] structure tensors: float32 fixed-sweep
    Jacobi (``plenoptic.eig``; the fused CUDA kernel on the GPU, the same rotations in PyTorch elsewhere), no
    cuSOLVER; float64 input stays float64 (PyTorch path)."""
    return eigvalsh5(M)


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
    if cfg.culling not in ("gsplat", "exact"):
        raise ValueError(f"culling must be 'gsplat' or 'exact', got {cfg.culling!r}")
    centre = render(gaussians, camera, derivatives=True, backend=cfg.backend, tangent=cfg.tangent,
                    culling=cfg.culling)
    D = median_depth_tensor(centre, cfg.min_alpha)  # stays on the device: no host sync before the array renders
    pos = array_offsets(cfg.array_size)
    if cfg.array_spacing not in ("median_depth", "fixed"):
        raise ValueError(f"array_spacing must be 'median_depth' or 'fixed', got {cfg.array_spacing!r}")
    cam = camera.to(device=D.device)
    spacing = cfg.baseline_px * D / camera.fx if cfg.array_spacing == "median_depth" else cfg.spacing
    right, up = cam.c2w[:3, 0], cam.c2w[:3, 1]
    K = pos.shape[0]
    others = [cam.translated((a * spacing) * right + (b * spacing) * up)
              for k, (a, b) in enumerate(pos.tolist()) if k != K // 2]
    dL_others = render_array_derivatives(gaussians, others, cfg) if others else centre["dL"][:0]
    dLs_t = torch.cat([dL_others[:K // 2], centre["dL"][None], dL_others[K // 2:]])
    scale = torch.ones(5, dtype=dLs_t.dtype, device=dLs_t.device)
    scale = torch.cat([D.to(dLs_t.dtype).expand(3), scale[3:]])
    dLs_t = dLs_t * scale  # spatial derivatives scaled by the median depth (sec. 3.2)
    M = structure_tensor(dLs_t, pos, cfg)
    ev = eigenvalues_desc(M)
    lam2 = ev[..., 2]
    edges = canny_edges(centre["rgb"], cfg.canny_low, cfg.canny_high)  # host copy (OpenCV)
    if bool(torch.isnan(D)):
        raise ValueError("the view renders empty (alpha = 0 everywhere): no depth for the camera array")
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
        "median_depth": D,
    }
    if return_renders:
        out["dL"] = dLs_t
    return out
