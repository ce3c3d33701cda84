"""CUDA backend: rgb, alpha, depth, dominant primitive and the 15 plenoptic derivative channels in one kernel pass,
for C cameras at once.

The kernels (``kernels/*.cu``, bindings ``kernels/ext.cpp``) are JIT-compiled with torch's extension tools on first
use and cached (``TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``); on the H100/H200 machine build
with ``TORCH_CUDA_ARCH_LIST=9.0``. With ``culling="gsplat"`` the pre-pass is gsplat 1.5.3's own CUDA projection and
tile lists (``gsplat_prepass.prepare_views_gsplat``): the kernel evaluates exactly the Gaussians, order and tile
lists gsplat trains and renders with, and nothing in a render synchronises with the host except gsplat's
``isect_tiles`` (it sizes its output). ``culling="exact"`` uses the reference's exact lists
(``gsplat_prepass.prepare_views_exact``, PyTorch, per camera). Feature channels beyond the colour go through the same
kernel (up to 16 per launch; wider features are rendered 16 at a time). Forward only: training on CUDA uses gsplat's
rasteriser (``plenoci_ns.splat``).
"""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Dict, Optional, Sequence

import torch
from torch import Tensor

from ..resources import data_dir
from .camera import Camera
from .gaussians import Gaussians
from .gsplat_prepass import PreparedViews, prepare_views_exact, prepare_views_gsplat
from .intersect import view_sh_degree

KERNEL_DIR = data_dir("kernels")
_SOURCES = ["ext.cpp", "plenoptic_render_fwd.cu", "sh_colors_fwd.cu", "eigh5_jacobi.cu", "structure_tensor.cu"]
MAX_FDIM = 16
TANGENTS = {"camera": 0, "angular": 1}


@lru_cache(maxsize=1)
def _extension():
    from torch.utils.cpp_extension import load  # deferred: slow import, only to build or load the extension

    missing = [s for s in _SOURCES if not (KERNEL_DIR / s).exists()]
    if missing:
        raise RuntimeError(f"CUDA sources {missing} not found in {KERNEL_DIR}: the installation lacks plenoci_ns/kernels "
                           "(reinstall plenoci-ns: `pip install .` or the wheel carries them).")
    return load(name="plenoci_kernels", sources=[str(KERNEL_DIR / s) for s in _SOURCES],
                extra_cflags=["-O3"], extra_cuda_cflags=["-O3", "-lineinfo"],
                verbose=bool(os.environ.get("PLENOCI_VERBOSE_BUILD")))


FIX = ("check the CUDA toolkit (nvcc on PATH or CUDA_HOME, matching torch.version.cuda) and a C++ compiler "
       "(`sudo apt-get install g++`); on the H100/H200 machine set TORCH_CUDA_ARCH_LIST=9.0; or pass backend='torch'. "
       "PLENOCI_VERBOSE_BUILD=1 shows the full build log.")


def available() -> bool:
    """True when CUDA is usable and the kernel builds (the build is attempted once and cached). A failed build is
    not swallowed: `build_error()` returns it and ``render(backend="auto")`` reports it once (``_build``)."""
    return torch.cuda.is_available() and build_error() is None


@lru_cache(maxsize=1)
def build_error() -> Optional[BaseException]:
    """None when CUDA is unusable or the kernel builds; else the exception the build raised (attempted once)."""
    if not torch.cuda.is_available():
        return None
    try:
        _extension()
    except Exception as e:  # noqa: BLE001 - handed to the caller, who reports (auto) or raises (backend='cuda')
        return e
    return None


def sh_colors_cuda(means: Tensor, shs: Tensor, origins: Tensor, degree: int, *, radii: Optional[Tensor] = None,
                   with_grad: bool = False):
    """Colours [C,N,3] of N Gaussians from C origins and (``with_grad``) their origin derivative [C,N,3,3]
    (``kernels/sh_colors_fwd.cu``; twin: ``sh.sh_colors``). means [N,3], shs [N,K,3], origins [C,3] float32 CUDA;
    radii [C,N,2] int32 (gsplat's projection) skips culled pairs (zeros)."""
    ext = _extension()
    empty = torch.zeros(0, dtype=torch.int32, device=means.device)
    colors, dc = ext.sh_colors_fwd(means.contiguous(), shs.contiguous(), origins.contiguous(),
                                   empty if radii is None else radii.contiguous(), int(degree), bool(with_grad))
    return colors, (dc.reshape(*colors.shape[:2], 3, 3) if with_grad else None)


def eigvalsh5_cuda(M: Tensor, sweeps: int = 6, clamp: bool = True) -> Tensor:
    """[...,5] eigenvalues (descending; clamped at 0 if ``clamp``) of symmetric float32 CUDA [...,5,5]: fixed-sweep
    Jacobi, one thread per matrix (``kernels/eigh5_jacobi.cu``; twin: ``plenoptic.eig.eigvalsh5_jacobi``)."""
    return _extension().eigh5_jacobi(M.to(torch.float32).contiguous(), int(sweeps), bool(clamp))


def blur_channels_last_cuda(x: Tensor, taps: Tensor, reflect: bool = True) -> Tensor:
    """Separable blur of a float32 CUDA [B,H,W,C] with 1D ``taps`` [2r+1] along W then H, reflect (else replicate)
    padding (``kernels/structure_tensor.cu``; twin: ``plenoptic.plenoci.blur_pixels``)."""
    ext = _extension()
    t = taps.to(device=x.device, dtype=torch.float32).contiguous()
    y = ext.blur_axis(x.to(torch.float32).contiguous(), t, 0, bool(reflect))
    return ext.blur_axis(y, t, 1, bool(reflect))


def structure_outer_cuda(g: Tensor, ws: Tensor) -> Tensor:
    """[P,5,5] ``sum_k ws_k sum_c g[k,p,c] g[k,p,c]^T`` of float32 CUDA g [K,P,3,5] (Di Zenzo + array window, eq. 8;
    ``kernels/structure_tensor.cu``; twin: the einsum in ``plenoptic.plenoci.structure_tensor``)."""
    K = g.shape[0]
    return _extension().structure_outer(g.reshape(K, -1, 15).to(torch.float32).contiguous(),
                                        ws.to(device=g.device, dtype=torch.float32).contiguous())


def prepare_views(gaussians: Gaussians, cameras: Sequence[Camera], *, derivatives: bool = False,
                  sh_degree: Optional[int] = None, scale_eps: Optional[float] = None, near_plane: float = 0.01,
                  culling: str = "gsplat") -> PreparedViews:
    """The pre-pass of ``render_cuda_batch`` (projection, culling, lists, colours) for cameras of one size."""
    if culling not in ("exact", "gsplat"):
        raise ValueError(f"culling must be 'exact' or 'gsplat', got {culling!r}")
    deg = view_sh_degree(gaussians, sh_degree)
    fn = prepare_views_gsplat if culling == "gsplat" else prepare_views_exact
    return fn(_extension(), gaussians, cameras, sh_degree=deg, scale_eps=scale_eps, near_plane=near_plane,
              with_color_grad=derivatives)


def render_cuda_batch(gaussians: Gaussians, cameras: Sequence[Camera], *, derivatives: bool = False,
                      features: Optional[Tensor] = None, sh_degree: Optional[int] = None,
                      background: Optional[Tensor] = None, scale_eps: Optional[float] = None,
                      near_plane: float = 0.01, tangent: str = "camera", culling: str = "gsplat",
                      return_basis: bool = True, views: Optional[PreparedViews] = None) -> Dict[str, Tensor]:
    """Render C cameras of one image size in one pre-pass and one kernel launch (float32, no autograd).

    Same arguments as ``render`` (``cameras`` a list), outputs with a leading camera dimension: ``rgb [C,H,W,3]``,
    ``alpha/depth/depth_z [C,H,W,1]``, ``dominant_id/dominant_weight/n_contrib [C,H,W]``, ``features [C,H,W,F]``,
    ``dL [C,H,W,3,5]`` and (``return_basis``) ``tangent_basis [C,H,W,2,3]``. ``views`` reuses a pre-pass from
    ``prepare_views`` (same cameras and options).
    """
    if gaussians.device.type != "cuda":
        raise ValueError("backend='cuda' needs the Gaussians on a CUDA device (gaussians.to('cuda'))")
    if gaussians.dtype != torch.float32:
        raise ValueError(f"backend='cuda' renders float32; got {gaussians.dtype} (use backend='torch' for float64)")
    if tangent not in TANGENTS:
        raise ValueError(f"tangent basis must be one of {sorted(TANGENTS)}, got {tangent!r}")
    ext = _extension()
    dev = gaussians.device
    with torch.no_grad():
        g = gaussians.detach()
        pv = views if views is not None else prepare_views(g, cameras, derivatives=derivatives, sh_degree=sh_degree,
                                                           scale_eps=scale_eps, near_plane=near_plane,
                                                           culling=culling)
        if derivatives and pv.dc_do is None:
            raise ValueError("views were prepared without derivatives")
        bg = torch.zeros(3, device=dev) if background is None else torch.as_tensor(background).to(dev, torch.float32)
        C, H, W = pv.n_cameras, pv.height, pv.width
        F = 0 if features is None else features.shape[1]
        empty = torch.zeros(1, device=dev)
        feats = None if F == 0 else features.detach().to(dev, torch.float32)

        def launch(feat_block: Optional[Tensor], deriv: bool, basis: bool):
            fd = 0 if feat_block is None else (8 if feat_block.shape[1] <= 8 else 16)
            fb = empty
            if feat_block is not None:
                fb = torch.zeros(feat_block.shape[0], fd, device=dev)
                fb[:, :feat_block.shape[1]] = feat_block
            return ext.render_fwd(pv.tile_offsets, pv.flatten_ids, pv.tiles_x, pv.tiles_y, W, H, pv.cams, pv.means,
                                  pv.M, pv.opacity, pv.colors, pv.dc_do if deriv else empty, pv.z, fb.contiguous(),
                                  bg.contiguous(), deriv, fd, TANGENTS[tangent], basis)

        want_basis = derivatives and return_basis
        first = None if F == 0 else feats[:, :MAX_FDIM]
        rgb, alpha, depth, depthz, dom, dom_w, feat, dL, count, basis = launch(first, derivatives, want_basis)
        alpha = alpha[..., None]
        covered = (alpha > 0).to(alpha.dtype)
        acc_a = alpha.clamp_min(1e-10)
        out = {"rgb": rgb, "alpha": alpha, "depth": depth[..., None] / acc_a * covered,
               "depth_z": depthz[..., None] / acc_a * covered, "dominant_id": dom.long(), "dominant_weight": dom_w,
               "n_contrib": count.long()}
        if F:
            blocks = [feat[..., :min(F, MAX_FDIM)]]
            for s in range(MAX_FDIM, F, MAX_FDIM):
                blocks.append(launch(feats[:, s:s + MAX_FDIM], False, False)[6][..., :min(MAX_FDIM, F - s)])
            out["features"] = torch.cat(blocks, -1)
        if derivatives:
            out["dL"] = dL.reshape(C, H, W, 3, 5)
            if want_basis:
                out["tangent_basis"] = basis.reshape(C, H, W, 2, 3)
    return out


def render_cuda(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False, features: Optional[Tensor] = None,
                sh_degree: Optional[int] = None, background: Optional[Tensor] = None, scale_eps: Optional[float] = None,
                near_plane: float = 0.01, tangent: str = "camera", culling: str = "exact") -> Dict[str, Tensor]:
    """CUDA twin of ``reference.render_torch`` for one camera (float32, no autograd). Same arguments and outputs."""
    out = render_cuda_batch(gaussians, [camera], derivatives=derivatives, features=features, sh_degree=sh_degree,
                            background=background, scale_eps=scale_eps, near_plane=near_plane, tangent=tangent,
                            culling=culling)
    return {k: v[0] for k, v in out.items()}
