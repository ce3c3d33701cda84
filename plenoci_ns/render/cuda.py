"""CUDA backend: rgb, alpha, depth, dominant primitive and the 15 plenoptic derivative channels in one kernel pass.

The kernel (``kernels/plenoptic_render_fwd.cu``) is JIT-compiled with torch's extension tools on first use and
cached (``TORCH_EXTENSIONS_DIR``, default ``~/.cache/torch_extensions``); on the H100/H200 machine build with
``TORCH_CUDA_ARCH_LIST=9.0``. Culling, depth order, tile lists, ray directions and tangent bases come from the same
PyTorch code as the reference (``intersect.py``, ``camera.py``), so both backends evaluate the same pairs in the
same order. Feature channels beyond the colour go through the same kernel (up to 16 per launch; wider features
are rendered 16 at a time). Forward only: training on CUDA uses gsplat's rasteriser (``plenoci_ns.splat``).
"""

from __future__ import annotations

import os
from functools import lru_cache
from typing import Dict, Optional

import torch
from torch import Tensor

from ..resources import data_dir
from .camera import Camera, tangent_basis
from .gaussians import Gaussians
from .intersect import prepare_view, tile_lists
from .reference import finish_outputs

KERNEL_DIR = data_dir("kernels")
_SOURCES = ["plenoptic_render_fwd.cu"]
MAX_FDIM = 16


@lru_cache(maxsize=1)
def _extension():
    from torch.utils.cpp_extension import load

    missing = [s for s in _SOURCES if not (KERNEL_DIR / s).exists()]
    if missing:
        raise RuntimeError(f"CUDA sources {missing} not found in {KERNEL_DIR}: the installation lacks plenoci_ns/kernels "
                           "(reinstall plenoci-ns: `pip install .` or the wheel carries them).")
    return load(name="plenoci_kernels", sources=[str(KERNEL_DIR / s) for s in _SOURCES],
                extra_cuda_cflags=["-O3", "-lineinfo"], verbose=bool(os.environ.get("PLENOCI_VERBOSE_BUILD")))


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


def render_cuda(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False, features: Optional[Tensor] = None,
                sh_degree: Optional[int] = None, background: Optional[Tensor] = None, scale_eps: Optional[float] = None,
                near_plane: float = 0.01, tangent: str = "camera", culling: str = "exact") -> Dict[str, Tensor]:
    """CUDA twin of ``reference.render_torch`` (float32, no autograd). Same arguments and outputs."""
    if gaussians.device.type != "cuda":
        raise ValueError("backend='cuda' needs the Gaussians on a CUDA device (gaussians.to('cuda'))")
    if gaussians.dtype != torch.float32:
        raise ValueError(f"backend='cuda' renders float32; got {gaussians.dtype} (use backend='torch' for float64)")
    ext = _extension()
    dev = gaussians.device
    with torch.no_grad():
        cam = camera.to(device=dev, dtype=torch.float32)
        bg = torch.zeros(3, device=dev) if background is None else torch.as_tensor(background).to(dev, torch.float32)
        prep = prepare_view(gaussians.detach(), cam, sh_degree=sh_degree, scale_eps=scale_eps, near_plane=near_plane,
                            with_color_grad=derivatives,
                            features=None if features is None else features.detach().to(dev, torch.float32))
        lists = tile_lists(prep, cam, culling=culling)
        dirs = cam.ray_directions().contiguous()
        basis = tangent_basis(dirs, cam, tangent).contiguous() if derivatives else None
        H, W = cam.height, cam.width
        F = 0 if features is None else features.shape[1]
        n = prep.ids.shape[0]
        empty = torch.zeros(1, device=dev)
        args = dict(
            tile_offsets=lists.tile_offsets.contiguous(), flatten_ids=lists.flatten_ids.to(torch.int32).contiguous(),
            M=prep.M.reshape(n, 9).contiguous(), gro=prep.gro.contiguous(), opacity=prep.opacity.contiguous(),
            colors=prep.colors.contiguous(),
            dc_do=prep.dc_do.reshape(n, 9).contiguous() if derivatives else empty,
            zc=prep.z.contiguous(), dirs=dirs, basis=basis if derivatives else empty, bg=bg.contiguous())

        def launch(feat_block: Optional[Tensor], deriv: bool):
            fd = 0 if feat_block is None else (8 if feat_block.shape[1] <= 8 else 16)
            fb = empty
            if feat_block is not None:
                fb = torch.zeros(n, fd, device=dev)
                fb[:, :feat_block.shape[1]] = feat_block
            return ext.render_fwd(args["tile_offsets"], args["flatten_ids"], lists.tiles_x, lists.tiles_y, W, H,
                                  args["M"], args["gro"], args["opacity"], args["colors"], args["dc_do"], args["zc"],
                                  fb.contiguous(), args["dirs"], args["basis"], args["bg"], deriv, fd)

        first = None if F == 0 else prep.features[:, :MAX_FDIM]
        rgb, alpha, depth, depthz, dom_row, dom_w, feat, dL, count = launch(first, derivatives)
        out = finish_outputs(prep, rgb=rgb, alpha=alpha[..., None], depth_acc=depth[..., None],
                             depthz_acc=depthz[..., None], dom_row=dom_row, dom_w=dom_w)
        out["n_contrib"] = count.long()
        if F:
            blocks = [feat[..., :min(F, MAX_FDIM)]]
            for s in range(MAX_FDIM, F, MAX_FDIM):
                blocks.append(launch(prep.features[:, s:s + MAX_FDIM], False)[6][..., :min(MAX_FDIM, F - s)])
            out["features"] = torch.cat(blocks, -1)
        if derivatives:
            out["dL"] = dL.reshape(H, W, 3, 5)
            out["tangent_basis"] = basis
    return out
