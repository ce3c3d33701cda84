"""Eigenvalues of batches of symmetric 5x5 matrices (the PlenoCI structure tensors, paper eq. 8) on any device.

A float32 cyclic Jacobi solver with a fixed number of sweeps: no cuSOLVER (whose batched ``syevBatched`` path
failed on an H100 with ``CUSOLVER_STATUS_INTERNAL_ERROR``), no host synchronisation, the same rotations on CPU and
GPU. ``eigvalsh5_jacobi`` is the pure-PyTorch implementation (batched over the leading dimensions, any device);
``eigvalsh5`` uses the fused CUDA kernel (``kernels/eigh5_jacobi.cu``, one thread per matrix, registers only) for
float32 CUDA tensors when the extension is available and the PyTorch one otherwise.

Rotation (Golub & Van Loan, sym.schur2), for each pair p < q of every sweep: ``tau = (a_qq - a_pp) / (2 a_pq)``,
``t = sign(tau) / (|tau| + sqrt(1 + tau^2))``, ``c = 1 / sqrt(1 + t^2)``, ``s = t c``, ``A <- J^T A J``. Each matrix is
scaled by its largest |entry| first, so the result is scale-invariant. Cyclic Jacobi converges quadratically; for
5x5 in float32, 6 sweeps reach the float32 rounding floor (``tests/test_eig.py`` measures this against float64
``torch.linalg.eigvalsh``).
"""

from __future__ import annotations

import torch
from torch import Tensor

from ..render import cuda as _cuda

JACOBI_SWEEPS = 6
_PAIRS = [(p, q) for p in range(5) for q in range(p + 1, 5)]


def eigvalsh5_jacobi(M: Tensor, sweeps: int = JACOBI_SWEEPS, clamp: bool = True) -> Tensor:
    """[..., 5] eigenvalues (descending) of symmetric [..., 5, 5] ``M`` by cyclic Jacobi in M's dtype (float32 or
    float64; pure PyTorch). Only the upper triangle is read. ``clamp`` clamps at 0 (PSD structure tensors)."""
    if M.shape[-2:] != (5, 5):
        raise ValueError(f"eigvalsh5_jacobi needs [..., 5, 5] matrices, got {tuple(M.shape)}")
    if not M.is_floating_point():
        raise ValueError(f"eigvalsh5_jacobi needs a floating tensor, got {M.dtype}")
    lead = M.shape[:-2]
    A = torch.triu(M.reshape(-1, 5, 5))
    A = A + torch.triu(A, 1).transpose(-1, -2)
    scale = A.abs().amax(dim=(-1, -2))
    safe = torch.where(scale > 0, scale, torch.ones_like(scale))
    A = A / safe[:, None, None]
    for _ in range(sweeps):
        for p, q in _PAIRS:
            apq = A[:, p, q]
            nz = apq != 0
            tau = (A[:, q, q] - A[:, p, p]) / (2 * torch.where(nz, apq, torch.ones_like(apq)))
            sgn = torch.where(tau >= 0, torch.ones_like(tau), -torch.ones_like(tau))
            big = tau.abs() > 1e15
            tau_s = torch.where(big, torch.zeros_like(tau), tau)
            t = torch.where(big, 0.5 / torch.where(big, tau, torch.ones_like(tau)),
                            sgn / (tau_s.abs() + torch.sqrt(1 + tau_s * tau_s)))
            t = torch.where(nz, t, torch.zeros_like(t))
            c = torch.rsqrt(1 + t * t)
            s = t * c
            c_, s_ = c[:, None], s[:, None]
            Ap, Aq = A[:, :, p], A[:, :, q]
            colp, colq = c_ * Ap - s_ * Aq, s_ * Ap + c_ * Aq
            A[:, :, p], A[:, :, q] = colp, colq
            Rp, Rq = A[:, p, :], A[:, q, :]
            rowp, rowq = c_ * Rp - s_ * Rq, s_ * Rp + c_ * Rq
            A[:, p, :], A[:, q, :] = rowp, rowq
    ev = torch.diagonal(A, dim1=-2, dim2=-1) * scale[:, None]
    ev = torch.sort(ev, dim=-1, descending=True).values
    if clamp:
        ev = ev.clamp_min(0)
    return ev.reshape(*lead, 5)


def eigvalsh5(M: Tensor, sweeps: int = JACOBI_SWEEPS, clamp: bool = True) -> Tensor:
    """[..., 5] eigenvalues (descending, clamped at 0 unless ``clamp=False``) of symmetric [..., 5, 5] ``M``.

    float32 CUDA tensors go through the fused Jacobi kernel when the plenoci CUDA extension is available, everything
    else through ``eigvalsh5_jacobi`` (same rotations and sweeps)."""
    if M.device.type == "cuda" and M.dtype == torch.float32:
        if _cuda.available():
            return _cuda.eigvalsh5_cuda(M, sweeps=sweeps, clamp=clamp)
    return eigvalsh5_jacobi(M, sweeps=sweeps, clamp=clamp)
