// Splatfacto colours of N Gaussians seen from C camera centres, and their derivative w.r.t. the camera centre
// (PlenoCI eq. 2: the only non-zero colour derivative). Wrapper: plenoci_ns/render/cuda.py (sh_colors_cuda);
// pure-PyTorch twin: plenoci_ns/render/sh.py (sh_colors), whose basis is gsplat 1.5.3's (SphericalHarmonicsCUDA.cu).
//
//   v = (mu - o) / |mu - o|, raw = sum_k b_k(v) coef_k + 0.5, colour = max(raw, 0)
//   dc/do = -(I - v v^T) G^T / |mu - o| where G[ch][m] = sum_k coef_k[ch] d b_k / d v_m; zero where raw <= 0.
// One thread per (camera, Gaussian); pairs that gsplat's projection culled (radii == 0) are skipped (zeros).

#include <cuda_runtime.h>
#include <torch/extension.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>

#include "sh_constants.h"

namespace plenoci {

__device__ __forceinline__ void sh_basis_and_grad(int degree, float x, float y, float z, float *b, float (*gb)[3],
                                                  bool grad) {
    constexpr float C0 = (float)plenoci_sh::C0, C1 = (float)plenoci_sh::C1;  // kernels/sh_constants.h
    constexpr float A2 = (float)plenoci_sh::A2, B2 = (float)plenoci_sh::B2;
    constexpr float C2a = (float)plenoci_sh::C2a, C2b = (float)plenoci_sh::C2b;
    constexpr float D3 = (float)plenoci_sh::D3, E3 = (float)plenoci_sh::E3;
    constexpr float F3a = (float)plenoci_sh::F3a, F3b = (float)plenoci_sh::F3b;
    constexpr float G3a = (float)plenoci_sh::G3a, G3b = (float)plenoci_sh::G3b;
    b[0] = C0;
    if (grad) { gb[0][0] = gb[0][1] = gb[0][2] = 0.f; }
    if (degree >= 1) {
        b[1] = -C1 * y; b[2] = C1 * z; b[3] = -C1 * x;
        if (grad) {
            gb[1][0] = 0.f; gb[1][1] = -C1; gb[1][2] = 0.f;
            gb[2][0] = 0.f; gb[2][1] = 0.f; gb[2][2] = C1;
            gb[3][0] = -C1; gb[3][1] = 0.f; gb[3][2] = 0.f;
        }
    }
    if (degree >= 2) {
        b[4] = A2 * 2.f * x * y; b[5] = B2 * z * y; b[6] = C2a * z * z - C2b; b[7] = B2 * z * x;
        b[8] = A2 * (x * x - y * y);
        if (grad) {
            gb[4][0] = 2.f * A2 * y; gb[4][1] = 2.f * A2 * x; gb[4][2] = 0.f;
            gb[5][0] = 0.f; gb[5][1] = B2 * z; gb[5][2] = B2 * y;
            gb[6][0] = 0.f; gb[6][1] = 0.f; gb[6][2] = 2.f * C2a * z;
            gb[7][0] = B2 * z; gb[7][1] = 0.f; gb[7][2] = B2 * x;
            gb[8][0] = 2.f * A2 * x; gb[8][1] = -2.f * A2 * y; gb[8][2] = 0.f;
        }
    }
    if (degree >= 3) {
        const float fC1 = x * x - y * y, fS1 = 2.f * x * y;
        const float fC2 = x * fC1 - y * fS1, fS2 = x * fS1 + y * fC1;
        const float F = -F3a * z * z + F3b, dF = -2.f * F3a * z;
        b[9] = D3 * fS2; b[10] = E3 * z * fS1; b[11] = F * y; b[12] = z * (G3a * z * z - G3b); b[13] = F * x;
        b[14] = E3 * z * fC1; b[15] = D3 * fC2;
        if (grad) {
            gb[9][0] = D3 * 6.f * x * y; gb[9][1] = D3 * 3.f * (x * x - y * y); gb[9][2] = 0.f;
            gb[10][0] = E3 * 2.f * y * z; gb[10][1] = E3 * 2.f * x * z; gb[10][2] = E3 * 2.f * x * y;
            gb[11][0] = 0.f; gb[11][1] = F; gb[11][2] = dF * y;
            gb[12][0] = 0.f; gb[12][1] = 0.f; gb[12][2] = 3.f * G3a * z * z - G3b;
            gb[13][0] = F; gb[13][1] = 0.f; gb[13][2] = dF * x;
            gb[14][0] = E3 * 2.f * x * z; gb[14][1] = -E3 * 2.f * y * z; gb[14][2] = E3 * (x * x - y * y);
            gb[15][0] = D3 * 3.f * (x * x - y * y); gb[15][1] = -D3 * 6.f * x * y; gb[15][2] = 0.f;
        }
    }
}

template <bool GRAD>
__global__ void sh_colors_kernel(const int C, const int N, const int K, const int degree,
                                 const float *__restrict__ means,    // [N, 3]
                                 const float *__restrict__ shs,      // [N, K, 3]
                                 const float *__restrict__ origins,  // [C, 3]
                                 const int32_t *__restrict__ radii,  // [C, N, 2] or nullptr
                                 float *__restrict__ colors,         // [C, N, 3]
                                 float *__restrict__ dc_do) {        // [C, N, 9] or nullptr
    const int64_t idx = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
    if (idx >= (int64_t)C * N) return;
    const int c = (int)(idx / N);
    const int64_t g = idx - (int64_t)c * N;
    if (radii != nullptr && (radii[idx * 2] <= 0 || radii[idx * 2 + 1] <= 0)) {
#pragma unroll
        for (int k = 0; k < 3; ++k) colors[idx * 3 + k] = 0.f;
        if (GRAD) {
#pragma unroll
            for (int k = 0; k < 9; ++k) dc_do[idx * 9 + k] = 0.f;
        }
        return;
    }
    const float dx = means[g * 3] - origins[c * 3], dy = means[g * 3 + 1] - origins[c * 3 + 1],
                dz = means[g * 3 + 2] - origins[c * 3 + 2];
    const float dist = sqrtf(dx * dx + dy * dy + dz * dz);
    const float inv = 1.f / dist;
    const float x = dx * inv, y = dy * inv, z = dz * inv;
    float b[16];
    float gb[GRAD ? 16 : 1][3];
    sh_basis_and_grad(degree, x, y, z, b, gb, GRAD);
    const int nb = (degree + 1) * (degree + 1);
    const float *coef = shs + g * K * 3;
    float raw[3] = {0.5f, 0.5f, 0.5f};
    float G[3][3] = {{0.f, 0.f, 0.f}, {0.f, 0.f, 0.f}, {0.f, 0.f, 0.f}};
    for (int k = 0; k < nb; ++k) {
        const float c0 = coef[k * 3], c1 = coef[k * 3 + 1], c2 = coef[k * 3 + 2];
        raw[0] += b[k] * c0; raw[1] += b[k] * c1; raw[2] += b[k] * c2;
        if (GRAD) {
#pragma unroll
            for (int m = 0; m < 3; ++m) { G[0][m] += c0 * gb[k][m]; G[1][m] += c1 * gb[k][m]; G[2][m] += c2 * gb[k][m]; }
        }
    }
#pragma unroll
    for (int ch = 0; ch < 3; ++ch) colors[idx * 3 + ch] = fmaxf(raw[ch], 0.f);
    if (GRAD) {
        const float vv[3] = {x, y, z};
#pragma unroll
        for (int ch = 0; ch < 3; ++ch) {
            const float gv = G[ch][0] * x + G[ch][1] * y + G[ch][2] * z;
            const float on = raw[ch] > 0.f ? -inv : 0.f;
#pragma unroll
            for (int m = 0; m < 3; ++m) dc_do[idx * 9 + ch * 3 + m] = on * (G[ch][m] - gv * vv[m]);
        }
    }
}

std::vector<torch::Tensor> sh_colors_fwd(torch::Tensor means, torch::Tensor shs, torch::Tensor origins,
                                         torch::Tensor radii, int64_t degree, bool with_grad) {
    TORCH_CHECK(means.is_cuda() && means.scalar_type() == at::kFloat && means.is_contiguous(), "means: float32 CUDA");
    TORCH_CHECK(shs.is_cuda() && shs.scalar_type() == at::kFloat && shs.is_contiguous() && shs.dim() == 3,
                "shs: contiguous float32 CUDA [N, K, 3]");
    TORCH_CHECK(origins.is_cuda() && origins.scalar_type() == at::kFloat && origins.is_contiguous(), "origins: [C, 3]");
    TORCH_CHECK(degree >= 0 && degree <= 3 && (degree + 1) * (degree + 1) <= shs.size(1), "bad SH degree");
    const int64_t N = means.size(0), C = origins.size(0);
    const bool has_radii = radii.numel() > 0;
    if (has_radii) {
        TORCH_CHECK(radii.is_cuda() && radii.scalar_type() == at::kInt && radii.is_contiguous() &&
                        radii.numel() == C * N * 2, "radii: int32 [C, N, 2]");
    }
    auto colors = torch::empty({C, N, 3}, means.options());
    auto dc = torch::empty({with_grad ? C : 1, with_grad ? N : 1, 9}, means.options());
    const int64_t total = C * N;
    if (total == 0) return {colors, dc};
    const int threads = 256;
    const unsigned blocks = (unsigned)((total + threads - 1) / threads);
    auto stream = c10::cuda::getCurrentCUDAStream();
    if (with_grad) {
        sh_colors_kernel<true><<<blocks, threads, 0, stream>>>(
            (int)C, (int)N, (int)shs.size(1), (int)degree, means.data_ptr<float>(), shs.data_ptr<float>(),
            origins.data_ptr<float>(), has_radii ? radii.data_ptr<int32_t>() : nullptr, colors.data_ptr<float>(),
            dc.data_ptr<float>());
    } else {
        sh_colors_kernel<false><<<blocks, threads, 0, stream>>>(
            (int)C, (int)N, (int)shs.size(1), (int)degree, means.data_ptr<float>(), shs.data_ptr<float>(),
            origins.data_ptr<float>(), has_radii ? radii.data_ptr<int32_t>() : nullptr, colors.data_ptr<float>(),
            nullptr);
    }
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return {colors, dc};
}

}  // namespace plenoci
