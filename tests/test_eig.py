"""The 5x5 Jacobi eigenvalue solver (plenoptic/eig.py) against float64 torch.linalg.eigvalsh, on CPU."""

from __future__ import annotations

import pytest
import torch

from plenoci_ns.plenoptic.eig import JACOBI_SWEEPS, eigvalsh5, eigvalsh5_jacobi


def _batches(n=4000, seed=0):
    g = torch.Generator().manual_seed(seed)
    X = torch.randn(n, 5, 7, generator=g, dtype=torch.float64)
    wishart = X @ X.transpose(-1, -2)
    Q, _ = torch.linalg.qr(torch.randn(n, 5, 5, generator=g, dtype=torch.float64))

    def spectrum(lam):
        return Q @ torch.diag_embed(torch.tensor(lam, dtype=torch.float64).expand(n, 5)) @ Q.transpose(-1, -2)

    # structure tensors: PSD, strongly graded (rank 2 + small third direction), with repeated eigenvalues
    return {"wishart": wishart, "graded": spectrum([1e3, 1e2, 1.0, 1e-2, 0.0]),
            "repeated": spectrum([5.0, 5.0, 5.0, 1.0, 1.0]), "rank1": spectrum([7.0, 0.0, 0.0, 0.0, 0.0]),
            "diagonal": torch.diag_embed(torch.rand(n, 5, generator=g, dtype=torch.float64)),
            "scaled": 1e-6 * wishart}


@pytest.mark.parametrize("kind", ["wishart", "graded", "repeated", "rank1", "diagonal", "scaled"])
def test_float32_jacobi_matches_float64_eigvalsh(kind):
    M = _batches()[kind]
    ref = torch.linalg.eigvalsh(M).flip(-1).clamp_min(0)
    ev = eigvalsh5_jacobi(M.to(torch.float32)).double()
    assert ev.shape == ref.shape
    assert (ev[:, :-1] >= ev[:, 1:]).all()  # descending
    scale = M.abs().amax((-1, -2))[:, None]
    err = float(((ev - ref).abs() / scale).max())
    print(f"{kind}: max |lambda - lambda_ref| / max|a| = {err:.2e} ({JACOBI_SWEEPS} sweeps, float32)")
    assert err <= 2e-5, err  # float32 rounding of the input is ~6e-8 relative; Jacobi adds a few ulps per sweep


def test_float64_jacobi_is_float64_accurate_and_batched_shapes():
    M = _batches(500)["graded"]
    ref = torch.linalg.eigvalsh(M).flip(-1).clamp_min(0)
    ev = eigvalsh5_jacobi(M)
    assert ev.dtype == torch.float64
    assert float(((ev - ref).abs() / 1e3).max()) <= 1e-12
    lead = eigvalsh5(M.reshape(10, 50, 5, 5))
    assert lead.shape == (10, 50, 5)
    assert torch.equal(lead.reshape(500, 5), ev)


def test_reads_upper_triangle_and_handles_zero_and_bad_shapes():
    M = _batches(50)["wishart"]
    noisy = M + torch.tril(torch.randn_like(M), -1)  # garbage below the diagonal is ignored
    assert torch.allclose(eigvalsh5_jacobi(noisy), eigvalsh5_jacobi(M))
    assert torch.equal(eigvalsh5_jacobi(torch.zeros(3, 5, 5)), torch.zeros(3, 5))
    assert (eigvalsh5_jacobi(-M, clamp=False) <= 0).all()
    with pytest.raises(ValueError, match="5, 5"):
        eigvalsh5_jacobi(torch.zeros(2, 4, 4))
