// Eigenvalues of a batch of symmetric 5x5 matrices (the PlenoCI structure tensors, paper eq. 8) by cyclic Jacobi
// rotations in float32: a fixed number of sweeps over the 10 (p, q) pairs, one thread per matrix, everything in
// registers; no cuSOLVER. Each matrix is scaled by its largest |entry| first (and back at the end).
// Wrapper: plenoci_ns/render/cuda.py (eigvalsh5_cuda); pure-PyTorch twin with the same rotations:
// plenoci_ns/plenoptic/eig.py (eigvalsh5_jacobi). Output: eigenvalues in descending order, clamped at 0.
//
// Rotation (Golub & Van Loan, sym.schur2): tau = (a_qq - a_pp) / (2 a_pq), t = sign(tau) / (|tau| + sqrt(1 + tau^2)),
// c = 1 / sqrt(1 + t^2), s = t c; A <- J^T A J with J_pp = J_qq = c, J_pq = s, J_qp = -s.

#include <cuda_runtime.h>
#include <torch/extension.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>

namespace plenoci {

template <int SWEEPS>
__global__ void eigh5_jacobi_kernel(const int64_t B, const float *__restrict__ in, float *__restrict__ out,
                                    const bool clamp) {
    const int64_t idx = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
    if (idx >= B) return;
    float a[5][5];
    float scale = 0.f;
#pragma unroll
    for (int r = 0; r < 5; ++r) {
#pragma unroll
        for (int c = 0; c < 5; ++c) {
            // symmetrise from the upper triangle (the assembly writes both; this makes the input exactly symmetric)
            const float x = r <= c ? in[idx * 25 + r * 5 + c] : in[idx * 25 + c * 5 + r];
            a[r][c] = x;
            scale = fmaxf(scale, fabsf(x));
        }
    }
    if (!(scale > 0.f) || !isfinite(scale)) {
#pragma unroll
        for (int k = 0; k < 5; ++k) out[idx * 5 + k] = scale > 0.f ? NAN : 0.f;
        return;
    }
    const float inv = 1.f / scale;
#pragma unroll
    for (int r = 0; r < 5; ++r) {
#pragma unroll
        for (int c = 0; c < 5; ++c) a[r][c] *= inv;
    }
#pragma unroll
    for (int sweep = 0; sweep < SWEEPS; ++sweep) {
#pragma unroll
        for (int p = 0; p < 4; ++p) {
#pragma unroll
            for (int q = p + 1; q < 5; ++q) {
                const float apq = a[p][q];
                if (apq != 0.f) {
                    const float tau = (a[q][q] - a[p][p]) / (2.f * apq);
                    float t;
                    if (fabsf(tau) > 1e15f) {
                        t = 0.5f / tau;
                    } else {
                        t = (tau >= 0.f ? 1.f : -1.f) / (fabsf(tau) + sqrtf(1.f + tau * tau));
                    }
                    const float c = rsqrtf(1.f + t * t), s = t * c;
#pragma unroll
                    for (int k = 0; k < 5; ++k) {  // columns: A J
                        const float akp = a[k][p], akq = a[k][q];
                        a[k][p] = c * akp - s * akq;
                        a[k][q] = s * akp + c * akq;
                    }
#pragma unroll
                    for (int k = 0; k < 5; ++k) {  // rows: J^T (A J)
                        const float apk = a[p][k], aqk = a[q][k];
                        a[p][k] = c * apk - s * aqk;
                        a[q][k] = s * apk + c * aqk;
                    }
                }
            }
        }
    }
    float e[5];
#pragma unroll
    for (int k = 0; k < 5; ++k) e[k] = a[k][k] * scale;
    // sort descending (10 compare-exchanges)
#pragma unroll
    for (int i = 0; i < 4; ++i) {
#pragma unroll
        for (int k = 0; k < 4 - i; ++k) {
            const float lo = fminf(e[k], e[k + 1]), hi = fmaxf(e[k], e[k + 1]);
            e[k] = hi; e[k + 1] = lo;
        }
    }
#pragma unroll
    for (int k = 0; k < 5; ++k) out[idx * 5 + k] = clamp ? fmaxf(e[k], 0.f) : e[k];
}

torch::Tensor eigh5_jacobi(torch::Tensor mats, int64_t sweeps, bool clamp) {
    TORCH_CHECK(mats.is_cuda() && mats.scalar_type() == at::kFloat && mats.is_contiguous(),
                "mats must be a contiguous float32 CUDA tensor");
    TORCH_CHECK(mats.dim() >= 2 && mats.size(-1) == 5 && mats.size(-2) == 5, "mats must be [..., 5, 5]");
    const int64_t B = mats.numel() / 25;
    auto sizes = mats.sizes().vec();
    sizes.pop_back();
    auto out = torch::empty(sizes, mats.options());
    if (B == 0) return out;
    const int threads = 128;
    const unsigned blocks = (unsigned)((B + threads - 1) / threads);
    auto stream = c10::cuda::getCurrentCUDAStream();
    const float *in = mats.data_ptr<float>();
    float *o = out.data_ptr<float>();
    switch (sweeps) {
        case 4: eigh5_jacobi_kernel<4><<<blocks, threads, 0, stream>>>(B, in, o, clamp); break;
        case 5: eigh5_jacobi_kernel<5><<<blocks, threads, 0, stream>>>(B, in, o, clamp); break;
        case 6: eigh5_jacobi_kernel<6><<<blocks, threads, 0, stream>>>(B, in, o, clamp); break;
        case 8: eigh5_jacobi_kernel<8><<<blocks, threads, 0, stream>>>(B, in, o, clamp); break;
        default: TORCH_CHECK(false, "sweeps must be 4, 5, 6 or 8");
    }
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return out;
}

}  // namespace plenoci
