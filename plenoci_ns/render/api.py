"""`render()`: one entry point over the torch reference, the compiled CPU backend and the CUDA kernel."""

from __future__ import annotations

from typing import Dict, Optional, Union

import torch
from torch import Tensor

from . import cpu as _cpu
from . import cuda as _cuda
from ._build import report_failure
from .camera import Camera
from .cpu import render_cpu
from .cuda import render_cuda
from .gaussians import Gaussians
from .reference import render_torch

BACKENDS = ("auto", "torch", "cpu", "cuda")

#: How many renders each backend did in this process (``backends_used()``): what reports record as "ran".
_USED: Dict[str, int] = {}


def backends_used() -> Dict[str, int]:
    """Backends that actually rendered in this process, name -> number of renders (``"auto"`` never appears: it is
    resolved first). Reports (``report.json``, training metadata) record this next to the backend asked for."""
    return dict(_USED)


def resolve_backend(gaussians: Gaussians, backend: str = "auto") -> str:
    """The backend ``render(gaussians, ..., backend=backend)`` uses (``gaussians``: the scene, or any tensor with its
    device and dtype).

    ``"auto"``: ``"cuda"`` for float32 Gaussians on a CUDA device when the kernel builds, ``"cpu"`` for Gaussians on
    the CPU when the C++ extension builds, ``"torch"`` otherwise. A compiled backend that should have been used but
    does not build is reported once (warning with the compiler's error and the fix, ``_build.build_failures()``).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend != "auto":
        return backend
    if gaussians.device.type == "cuda":
        if gaussians.dtype != torch.float32:
            return "torch"
        if _cuda.available():
            return "cuda"
        err = getattr(_cuda, "build_error", lambda: None)()
        if err is not None:
            report_failure("cuda", err, getattr(_cuda, "FIX", "see the error above, or pass backend='torch'"))
        return "torch"
    if gaussians.device.type == "cpu":
        err = _cpu.build_error()
        if err is None:
            return "cpu"
        report_failure("cpu", err, _cpu.FIX)
    return "torch"


def render(gaussians: Gaussians, camera: Camera, *, derivatives: bool = False,
           features: Union[None, bool, Tensor] = None, backend: str = "auto", sh_degree: Optional[int] = None,
           background: Optional[Tensor] = None, scale_eps: Optional[float] = None, near_plane: float = 0.01,
           tangent: str = "camera", culling: str = "exact") -> Dict[str, Tensor]:
    """Render one view of ``gaussians`` with 3DGUT eval3d semantics (gsplat 1.5.3) and, optionally, plenoptic
    derivatives (paper eq. 2).

    Args:
        gaussians: the scene, N Gaussians.
        camera: pinhole camera (OpenGL c2w), image H x W.
        derivatives: also return ``dL`` and ``tangent_basis``.
        features: extra per-Gaussian channels to alpha-blend: a [N,F] tensor, or True for ``gaussians.features``.
        backend: ``"torch"`` (reference, CPU/GPU, float32/float64, autograd), ``"cpu"`` (compiled C++/OpenMP
            twin of the reference, CPU tensors, float32/float64, autograd; built on first use), ``"cuda"`` (one-pass
            kernel, float32, CUDA tensors, no autograd) or ``"auto"`` (see `resolve_backend`: cuda, then cpu, then
            torch; a compiled backend that fails to build is reported once, never skipped silently).
        sh_degree: SH degree to evaluate (default: all the coefficients carry).
        background: [3] colour behind the scene (default black), blended with the final transmittance.
        scale_eps: epsilon added to the scales, ``S^-1 = 1/(s + eps)`` (supplementary A; 1e-3 in the paper);
            None uses ``gaussians.scale_eps`` (what the checkpoint was trained with).
        near_plane: Gaussians whose centre is nearer (camera z) are culled, as gsplat.
        tangent: direction-derivative basis, ``"camera"`` (default, world-orientation independent) or
            ``"angular"`` (the paper's azimuth/elevation about world z, J_ang); see `tangent_basis`.
        culling: ``"exact"`` (default: every pair that can reach alpha >= 1/255) or ``"gsplat"`` (gsplat 1.5.3's 3DGUT
            culling and tile boxes, to reproduce gsplat's renders pair for pair; see ``intersect.gsplat_ut_tiles``).

    Returns:
        dict with ``rgb [H,W,3]``, ``alpha [H,W,1]``, ``depth [H,W,1]`` (expected distance along the ray to each
        Gaussian's max-response point, ``sum w_i tau_i / sum w_i``), ``depth_z [H,W,1]`` (expected camera z of
        the centres, gsplat's "ED"), ``dominant_id [H,W]`` int64 (argmax_i alpha_i T_i, -1 where none),
        ``dominant_weight [H,W]`` (its alpha_i T_i), ``n_contrib [H,W]`` (number of contributing Gaussians);
        ``features [H,W,F]`` when requested; with derivatives
        ``dL [H,W,3,5]`` (colour channel x [d/dx, d/dy, d/dz of the ray origin in world axes, d/du, d/dv of the
        ray direction]) and ``tangent_basis [H,W,2,3]`` (u and v).
    """
    if features is True:
        if gaussians.features is None:
            raise ValueError("features=True but the Gaussians carry no features")
        features = gaussians.features
    elif features is False:
        features = None
    backend = resolve_backend(gaussians, backend)
    _USED[backend] = _USED.get(backend, 0) + 1
    if backend == "cpu":
        return render_cpu(gaussians, camera, derivatives=derivatives, features=features, sh_degree=sh_degree,
                          background=background, scale_eps=scale_eps, near_plane=near_plane, tangent=tangent,
                          culling=culling)
    if backend == "cuda":
        return render_cuda(gaussians, camera, derivatives=derivatives, features=features, sh_degree=sh_degree,
                           background=background, scale_eps=scale_eps, near_plane=near_plane, tangent=tangent,
                           culling=culling)
    return render_torch(gaussians, camera, derivatives=derivatives, features=features, sh_degree=sh_degree,
                        background=background, scale_eps=scale_eps, near_plane=near_plane, tangent=tangent,
                        culling=culling)
