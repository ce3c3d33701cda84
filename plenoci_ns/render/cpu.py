"""Compiled CPU backend: the reference renderer's per-pixel loop in C++ (OpenMP over tiles), forward and backward.

``render(..., backend="cpu")`` gives exactly the reference's outputs (``reference.render_torch``: rgb, alpha, depth,
depth_z, dominant id and weight, contributor counts, feature channels and the 15 plenoptic derivative channels),
float32 or float64, and is differentiable w.r.t. every Gaussian parameter (means, quats, scales, opacities, SH
coefficients, features) through ``rgb``, ``alpha``, ``depth``, ``depth_z`` and ``features``, as the reference is
(``dL``, ``dominant_*`` and ``n_contrib`` carry no gradient in either backend).

Split of the work:

- Pre-pass: culling and depth sort as the reference (``intersect.prepare_view``: the same rows in the same order;
  the selection and stable sort in C++, ``view_rows_cpu``),
  then the per-row activations, ``M``, ``gro``, camera depth and SH colours (with their origin derivative) in one
  C++ pass with its own backward (``kernels/cpu/prepare.cpp``, ``prepare_view_cpu``; the PyTorch ops of
  ``prepare_view`` took a third of a 160x120 render), and the reference's tile lists with the rows' pixel ranges in
  C++ (``kernels/cpu/tiles.cpp``, ``tile_lists_cpu``: the same lists in the same order as ``intersect.tile_lists``).
- C++ rasteriser (``kernels/cpu/``): ``render_fwd.cpp`` screens each pixel's tile list in float64 exactly as the
  reference does (``reference._screen_tile``: alpha >= 1/255, early stop at T <= 1e-4), so both evaluate the same
  pairs in the same order, then blends them in the input dtype (float32: with the screening's float64 alpha,
  transmittance and ray terms, ``common.h`` ``Hit``); ``render_bwd.cpp`` is the reverse pass (back to
  front over each pixel's contributors, which the forward saves) giving the gradients of the per-row inputs
  ``M = S^-1 R^T [n,3,3]``, ``gro = M (o - mu) [n,3]``, ``opacity [n]``, ``colors [n,3]``, camera depth ``z [n]``,
  ``features [n,F]`` and the background ``[3]``.

The extension is JIT-compiled on first use with ``-O3 -fopenmp`` (no ``-march=native``: the cached build may be
shared by machines with different CPUs) and cached by torch (``TORCH_EXTENSIONS_DIR``, default
``~/.cache/torch_extensions``, one folder ``plenoci_cpu_render_<hash>`` per checkout and source version); it needs
a C++ compiler (g++) and ninja. Threads: ``torch.get_num_threads()``.
"""

from __future__ import annotations

import hashlib
import math
import os
from functools import lru_cache, partial
from pathlib import Path
from typing import Dict, Optional

import torch
from torch import Tensor

from .. import OMP_WAIT_POLICY
from ..resources import data_dir
from ._build import BuildError, require_cxx, require_ninja
from .camera import Camera, tangent_basis
from .gaussians import Gaussians
from .intersect import TILE_SIZE, PreparedView, TileLists, gsplat_ut_tiles, view_sh_degree
from .reference import finish_outputs

KERNEL_DIR = data_dir("kernels") / "cpu"
_SOURCES = ["render_fwd.cpp", "render_bwd.cpp", "prepare.cpp", "tiles.cpp", "ext.cpp"]
_HEADERS = ["common.h", "../sh_constants.h"]  # relative to KERNEL_DIR (kernels/cpu); the SH constants are shared with CUDA
EXTENSION_NAME = "plenoci_cpu_render"
FIX = ("install a C++ compiler (Debian/Ubuntu: `sudo apt-get install g++`) and ninja (`pip install ninja`), "
       "reinstall plenoci-ns if plenoci_ns/kernels/cpu is missing, or pass backend='torch' to use the reference "
       "on purpose. PLENOCI_VERBOSE_BUILD=1 shows the full build log.")


@lru_cache(maxsize=1)
def _extension():
    """Build (first call, ~1 min) or load (cached) the C++ extension. Raises BuildError / RuntimeError."""
    missing = [s for s in _SOURCES + _HEADERS if not (KERNEL_DIR / s).exists()]
    if missing:
        raise BuildError(f"CPU renderer sources {missing} not found in {KERNEL_DIR}: the installation lacks "
                         "plenoci_ns/kernels/cpu; reinstall plenoci-ns (`pip install .` or the wheel) or use a checkout "
                         "that has kernels/cpu/ (`pip install -e .`).")
    require_cxx()
    ninja_version = require_ninja()
    from torch.utils.cpp_extension import load  # deferred: slow import, only to build or load the extension

    # One cache folder per checkout, source version and ninja version (name + hash of the sources, their folder and
    # ninja's version): two checkouts, or two ninjas (which cannot read each other's build log), sharing
    # ~/.cache/torch_extensions would otherwise rebuild over each other on every first call of a process.
    h = hashlib.sha1(str(KERNEL_DIR).encode())
    h.update(ninja_version.encode())
    for s in _SOURCES + _HEADERS:
        h.update((KERNEL_DIR / s).read_bytes())
    return load(name=f"{EXTENSION_NAME}_{h.hexdigest()[:10]}", sources=[str(KERNEL_DIR / s) for s in _SOURCES],
                extra_include_paths=[str(KERNEL_DIR)], extra_cflags=["-O3", "-fopenmp"],
                extra_ldflags=["-fopenmp"],
                verbose=bool(os.environ.get("PLENOCI_VERBOSE_BUILD")))


def wait_policy_note() -> str:
    """'' when OpenMP threads wait passively (or run alone), else a hint to set OMP_WAIT_POLICY=PASSIVE
    (plenoci_ns/__init__.py says why; it cannot be changed once torch has started its threads)."""
    if OMP_WAIT_POLICY == "PASSIVE" or torch.get_num_threads() < 2:
        return ""
    return (f"; OpenMP wait policy {OMP_WAIT_POLICY}: on a machine with other busy processes a CPU training step "
            "can be several times slower (BENCHMARKS.md); `export OMP_WAIT_POLICY=PASSIVE` before ns-train avoids it")


def available() -> bool:
    """True when the extension builds (attempted once per process). The error itself: `build_error()`."""
    return build_error() is None


@lru_cache(maxsize=1)
def build_error() -> Optional[BaseException]:
    """None when the extension builds, else the exception the build raised (attempted once per process)."""
    try:
        _extension()
    except Exception as e:  # noqa: BLE001 - handed to the caller, who reports or raises it
        return e
    return None


def kept_buffer_bytes() -> int:
    """Bytes the compiled backend keeps allocated between calls (per-thread pair staging of the forward, per-thread
    float64 gradients of the backward; they grow to the largest frame and model rendered and are reused so that a
    training step does not fault in fresh pages). 0 when the extension was not loaded in this process."""
    if _extension.cache_info().currsize == 0:  # never loaded (a failed build is not cached either)
        return 0
    return int(_extension().kept_buffer_bytes())


def release_buffers() -> int:
    """Free the buffers of :func:`kept_buffer_bytes` (the next render allocates them again); returns the bytes
    freed. Called when a training ends (``splat.trainer``), so that a process that goes on (a diff after training,
    a notebook, the viewer) does not hold a training's high-water mark."""
    if _extension.cache_info().currsize == 0:
        return 0
    return int(_extension().release_buffers())


def _grad_or_zeros(g: Optional[Tensor], shape, dtype) -> Tensor:
    """An upstream gradient as the C++ backward passes take it: contiguous, zeros where autograd gave none."""
    return torch.zeros(shape, dtype=dtype) if g is None else g.contiguous()


class _Rasterize(torch.autograd.Function):
    """C++ blend of the prepared rows. Differentiable inputs: M [n,9], gro [n,3], opacity [n], colors [n,3],
    z [n], feats [n,F], bg [3]; ``static`` holds the tile lists, rays, tangent basis and colour derivatives."""

    @staticmethod
    def forward(ctx, M, gro, opacity, colors, z, feats, bg, static):
        ext = _extension()
        lists, ranges, dirs, basis, dc_do, W, H, derivatives = static
        save = any(ctx.needs_input_grad[:7])
        out = ext.render_fwd(lists.tile_offsets, lists.flatten_ids, lists.tiles_x, lists.tiles_y, W, H, M, gro,
                             opacity, colors, dc_do, z, feats, dirs, basis, bg, ranges, derivatives, save)
        rgb, alpha, depth, depthz, dom_row, dom_w, feat, dL, count, pair_pos, pix_offsets, pair_ex = out
        ctx.mark_non_differentiable(dom_row, dom_w, dL, count)
        ctx.dims = (lists.tiles_x, lists.tiles_y, W, H)
        if save:
            ctx.save_for_backward(M, gro, opacity, colors, z, feats, bg, dirs, pair_pos, pair_ex, pix_offsets,
                                  lists.tile_offsets, lists.flatten_ids)
        return rgb, alpha, depth, depthz, feat, dom_row, dom_w, dL, count

    @staticmethod
    def backward(ctx, g_rgb, g_alpha, g_depth, g_depthz, g_feat, *_):
        M, gro, opacity, colors, z, feats, bg, dirs, pair_pos, pair_ex, pix_offsets, tile_offsets, flatten_ids = \
            ctx.saved_tensors
        tiles_x, tiles_y, W, H = ctx.dims
        grad = partial(_grad_or_zeros, dtype=M.dtype)
        F = feats.shape[1]
        dM, dgro, dop, dcol, dz, df, dbg = _extension().render_bwd(
            pair_pos, pair_ex, pix_offsets, tile_offsets, flatten_ids, tiles_x, tiles_y, W, H, M, gro, opacity, colors, z, feats, dirs, bg,
            grad(g_rgb, (H, W, 3)), grad(g_alpha, (H, W)), grad(g_depth, (H, W)), grad(g_depthz, (H, W)),
            grad(g_feat, (H, W, F)))
        return dM, dgro, dop, dcol, dz, df, dbg, None


class _Prepare(torch.autograd.Function):
    """C++ pre-pass of the kept rows ``ids`` (kernels/cpu/prepare.cpp). Differentiable inputs: means [N,3], quats
    [N,4], log scales [N,3], opacity logits [N], SH DC [N,3] and rest [N,K,3]; outputs M [n,9], RS [n,9], gro [n,3],
    opacity [n], colours [n,3], dc/do [n,9] (no gradient), z [n], the rows' means [n,3] (no gradient)."""

    @staticmethod
    def forward(ctx, means, quats, scales, logits, f_dc, f_rest, static):
        ids, origin, rz, deg, eps, with_dc = static
        out = _extension().prepare_fwd(means, quats, scales, logits, f_dc, f_rest, ids, origin, rz, deg, eps, with_dc)
        ctx.mark_non_differentiable(out[1], out[5], out[7])
        ctx.static = static
        ctx.save_for_backward(means, quats, scales, logits, f_dc, f_rest)
        return tuple(out)

    @staticmethod
    def backward(ctx, gM, _gRS, ggro, gop, gcol, _gdc, gz, _gmu):
        means, quats, scales, logits, f_dc, f_rest = ctx.saved_tensors
        ids, origin, rz, deg, eps, _ = ctx.static
        n = ids.shape[0]
        grad = partial(_grad_or_zeros, dtype=means.dtype)
        d = _extension().prepare_bwd(means, quats, scales, logits, f_dc, f_rest, ids, origin, rz, deg, eps,
                                     grad(gM, (n, 9)), grad(ggro, (n, 3)), grad(gop, (n,)), grad(gcol, (n, 3)),
                                     grad(gz, (n,)))
        return (*d, None)


def view_rows_cpu(gaussians: Gaussians, z_all: Tensor, near_plane: float) -> Tensor:
    """``intersect.view_rows`` with the selection and the stable depth sort in C++ (kernels/cpu/prepare.cpp, a radix
    sort): the same [n] int64 ids in the same order, given the same depths ``z_all`` [N] (computed by torch)."""
    return _extension().view_rows(z_all.detach().contiguous(), gaussians.opacity().detach().reshape(-1).contiguous(),
                                  float(near_plane))


def prepare_view_cpu(gaussians: Gaussians, camera: Camera, *, sh_degree: Optional[int] = None,
                     scale_eps: Optional[float] = None, near_plane: float = 0.01, with_color_grad: bool = False,
                     features: Optional[Tensor] = None) -> PreparedView:
    """``intersect.prepare_view`` with the per-row work in C++ (same rows, same order, same values to rounding;
    differentiable w.r.t. every Gaussian parameter). ``shs`` of the result is empty: the CPU rasteriser does not
    evaluate colours per ray."""
    deg = view_sh_degree(gaussians, sh_degree)
    dt = gaussians.dtype
    o = camera.origin.to(gaussians.means)
    Rcv = camera.rotation_cv().to(gaussians.means)
    with torch.no_grad():  # the rows and their order of intersect.prepare_view
        ids = view_rows_cpu(gaussians, (gaussians.means - o) @ Rcv[:, 2], near_plane)
    eps = float(gaussians.scale_eps if scale_eps is None else scale_eps)
    static = (ids, o.detach().contiguous(), Rcv[:, 2].detach().contiguous(), deg, eps, bool(with_color_grad))
    M, RS, gro, opacity, colors, dc_do, z, mu = _Prepare.apply(
        gaussians.means.contiguous(), gaussians.quats.contiguous(), gaussians.scales.contiguous(),
        gaussians.opacities.reshape(-1).contiguous(), gaussians.features_dc.contiguous(),
        gaussians.features_rest.contiguous(), static)
    n = ids.shape[0]
    return PreparedView(ids=ids, means=mu, M=M.reshape(n, 3, 3), RS=RS.reshape(n, 3, 3), opacity=opacity,
                        colors=colors, dc_do=dc_do.reshape(n, 3, 3) if with_color_grad else None, gro=gro, z=z,
                        features=None if features is None else features[ids], shs=torch.zeros(n, 0, 3, dtype=dt),
                        sh_degree=deg)


def tile_lists_cpu(prep: PreparedView, camera: Camera, culling: str = "exact") -> TileLists:
    """``intersect.tile_lists`` in C++ (kernels/cpu/tiles.cpp): the same lists, rows in the same order, for both
    cullings, always with ``pixel_ranges`` [n,4] int32 (``intersect.ellipsoid_pixel_ranges``, which the rasteriser's
    block sub-lists need; computed in float64). ``culling="gsplat"`` takes its tile boxes from
    ``intersect.gsplat_ut_tiles`` (PyTorch) and only expands them in C++."""
    if culling not in ("exact", "gsplat"):
        raise ValueError(f"culling must be 'exact' or 'gsplat', got {culling!r}")
    ext = _extension()
    W, H = camera.width, camera.height
    tx_n, ty_n = math.ceil(W / TILE_SIZE), math.ceil(H / TILE_SIZE)
    with torch.no_grad():
        ranges, onscreen = ext.ellipsoid_ranges(
            prep.means.detach().contiguous(), prep.RS.detach().contiguous(), prep.opacity.detach().contiguous(),
            camera.origin, camera.rotation_cv(), camera.fx, camera.fy, camera.cx, camera.cy, W, H)
        if culling == "exact" or prep.ids.shape[0] == 0:
            offsets, ids = ext.expand_tiles(ranges, onscreen, TILE_SIZE, tx_n, ty_n)
        else:
            tx0, tx1, ty0, ty1, valid = gsplat_ut_tiles(prep, camera, TILE_SIZE)
            offsets, ids = ext.expand_tiles(torch.stack([tx0, tx1, ty0, ty1], -1), valid, 1, tx_n, ty_n)
    return TileLists(offsets, ids, tx_n, ty_n, pixel_ranges=ranges)


def render_cpu(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False, features: Optional[Tensor] = None,
               sh_degree: Optional[int] = None, background: Optional[Tensor] = None, scale_eps: Optional[float] = None,
               near_plane: float = 0.01, tangent: str = "camera", culling: str = "exact") -> Dict[str, Tensor]:
    """Compiled CPU twin of ``reference.render_torch`` (float32 or float64, autograd). Same arguments and outputs
    (see ``plenoci_ns.render.render``): rgb [H,W,3], alpha/depth/depth_z [H,W,1], dominant_id/n_contrib [H,W]
    int64, dominant_weight [H,W], features [H,W,F], dL [H,W,3,5], tangent_basis [H,W,2,3]."""
    if gaussians.device.type != "cpu":
        raise ValueError(f"backend='cpu' needs the Gaussians on the CPU, got {gaussians.device} "
                         "(gaussians.to('cpu'), or backend='cuda' / 'auto' on a GPU)")
    dt = gaussians.dtype
    if dt not in (torch.float32, torch.float64):
        raise ValueError(f"backend='cpu' renders float32 or float64; got {dt}")
    err = build_error()  # raise the build error (with its message and the fix) before any work
    if err is not None:
        raise BuildError(f"backend='cpu' is not available, its build failed: {err}\nFix: {FIX}") from err
    cam = camera.to(device="cpu", dtype=dt)
    bg = torch.zeros(3, dtype=dt) if background is None else torch.as_tensor(background).to("cpu", dt)
    prep = prepare_view_cpu(gaussians, cam, sh_degree=sh_degree, scale_eps=scale_eps, near_plane=near_plane,
                            with_color_grad=derivatives, features=None if features is None else features.to("cpu", dt))
    lists = tile_lists_cpu(prep, cam, culling=culling)
    H, W = cam.height, cam.width
    n = prep.ids.shape[0]
    # per-row pixel ranges: each pixel screens only the rows that can reach it (render_fwd.cpp)
    ranges = lists.pixel_ranges
    with torch.no_grad():
        dirs = cam.ray_directions().contiguous()
        basis = tangent_basis(dirs, cam, tangent).contiguous() if derivatives else torch.zeros(0, dtype=dt)
        dc_do = prep.dc_do.detach().reshape(n, 9).contiguous() if derivatives else torch.zeros(0, dtype=dt)
    feats = prep.features if prep.features is not None else torch.zeros(n, 0, dtype=dt)
    static = (lists, ranges, dirs, basis, dc_do, W, H, bool(derivatives))
    rgb, alpha, depth, depthz, feat, dom_row, dom_w, dL, count = _Rasterize.apply(
        prep.M.reshape(n, 9).contiguous(), prep.gro.contiguous(), prep.opacity.contiguous(),
        prep.colors.contiguous(), prep.z.contiguous(), feats.contiguous(), bg.contiguous(), static)
    out = finish_outputs(prep, rgb=rgb, alpha=alpha[..., None], depth_acc=depth[..., None],
                         depthz_acc=depthz[..., None], dom_row=dom_row, dom_w=dom_w)
    out["n_contrib"] = count
    if features is not None:
        out["features"] = feat
    if derivatives:
        out["dL"] = dL.reshape(H, W, 3, 5)
        out["tangent_basis"] = basis
    return out
