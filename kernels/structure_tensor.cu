// PlenoCI structure tensor assembly on the GPU (paper eq. 7-8), channels-last, without the permutes and pads of the
// PyTorch version (plenoci_ns/plenoptic/plenoci.py: blur_pixels, structure_tensor; its wrappers in
// plenoci_ns/render/cuda.py: blur_channels_last_cuda, structure_outer_cuda):
//   blur_axis:  one pass of a separable Gaussian blur of [B, H, W, C] along W (axis 0) or H (axis 1), taps [2r+1],
//               reflect padding (x[-i] = x[i], as torch.nn.functional.pad(mode="reflect")) or replicate padding;
//   outer:      M[p] = sum_k ws_k sum_c g[k, p, c, :] g[k, p, c, :]^T for g [K, P, 3, 5] -> [P, 5, 5] (Di Zenzo over
//               the colour channels, aggregated over the array with the centre camera's weights ws).

#include <cuda_runtime.h>
#include <torch/extension.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>

namespace plenoci {

__device__ __forceinline__ int pad_index(int i, int n, bool reflect) {
    if (reflect) {
        if (i < 0) i = -i;
        if (i >= n) i = 2 * (n - 1) - i;
        return i;
    }
    return i < 0 ? 0 : (i >= n ? n - 1 : i);
}

__global__ void blur_axis_kernel(const float *__restrict__ in, float *__restrict__ out, const int64_t B, const int H,
                                 const int W, const int C, const float *__restrict__ taps, const int r,
                                 const int axis, const bool reflect) {
    const int64_t idx = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
    const int64_t total = B * H * W * C;
    if (idx >= total) return;
    const int c = (int)(idx % C);
    const int64_t pix = idx / C;
    const int w = (int)(pix % W);
    const int64_t bh = pix / W;
    const int h = (int)(bh % H);
    const int64_t b = bh / H;
    float acc = 0.f;
    if (axis == 0) {
        const float *row = in + (b * H + h) * (int64_t)W * C;
        for (int t = -r; t <= r; ++t) acc += taps[t + r] * row[(int64_t)pad_index(w + t, W, reflect) * C + c];
    } else {
        const float *col = in + b * (int64_t)H * W * C + (int64_t)w * C + c;
        for (int t = -r; t <= r; ++t) acc += taps[t + r] * col[(int64_t)pad_index(h + t, H, reflect) * W * C];
    }
    out[idx] = acc;
}

__global__ void outer_kernel(const float *__restrict__ g, const float *__restrict__ ws, float *__restrict__ out,
                             const int K, const int64_t P) {
    const int64_t p = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
    if (p >= P) return;
    float acc[15];
#pragma unroll
    for (int k = 0; k < 15; ++k) acc[k] = 0.f;
    for (int k = 0; k < K; ++k) {
        const float wk = ws[k];
        const float *gp = g + ((int64_t)k * P + p) * 15;
#pragma unroll
        for (int c = 0; c < 3; ++c) {
            float v[5];
#pragma unroll
            for (int i = 0; i < 5; ++i) v[i] = gp[c * 5 + i];
            int n = 0;
#pragma unroll
            for (int i = 0; i < 5; ++i) {
#pragma unroll
                for (int j = i; j < 5; ++j) acc[n++] += wk * v[i] * v[j];
            }
        }
    }
    float *o = out + p * 25;
    int n = 0;
#pragma unroll
    for (int i = 0; i < 5; ++i) {
#pragma unroll
        for (int j = i; j < 5; ++j) {
            o[i * 5 + j] = acc[n];
            o[j * 5 + i] = acc[n];
            ++n;
        }
    }
}

torch::Tensor blur_axis(torch::Tensor x, torch::Tensor taps, int64_t axis, bool reflect) {
    TORCH_CHECK(x.is_cuda() && x.scalar_type() == at::kFloat && x.is_contiguous() && x.dim() == 4,
                "x must be a contiguous float32 CUDA [B, H, W, C]");
    TORCH_CHECK(taps.is_cuda() && taps.scalar_type() == at::kFloat && taps.is_contiguous() && taps.numel() % 2 == 1,
                "taps must be a float32 CUDA tensor of odd length");
    TORCH_CHECK(axis == 0 || axis == 1, "axis must be 0 (W) or 1 (H)");
    auto out = torch::empty_like(x);
    const int64_t total = x.numel();
    if (total == 0) return out;
    const int threads = 256;
    blur_axis_kernel<<<(unsigned)((total + threads - 1) / threads), threads, 0, c10::cuda::getCurrentCUDAStream()>>>(
        x.data_ptr<float>(), out.data_ptr<float>(), x.size(0), (int)x.size(1), (int)x.size(2), (int)x.size(3),
        taps.data_ptr<float>(), (int)(taps.numel() / 2), (int)axis, reflect);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return out;
}

torch::Tensor structure_outer(torch::Tensor g, torch::Tensor ws) {
    TORCH_CHECK(g.is_cuda() && g.scalar_type() == at::kFloat && g.is_contiguous() && g.dim() == 3 && g.size(2) == 15,
                "g must be a contiguous float32 CUDA [K, P, 15]");
    TORCH_CHECK(ws.is_cuda() && ws.scalar_type() == at::kFloat && ws.numel() == g.size(0), "ws must be [K]");
    const int64_t K = g.size(0), P = g.size(1);
    auto out = torch::empty({P, 5, 5}, g.options());
    if (P == 0) return out;
    const int threads = 128;
    outer_kernel<<<(unsigned)((P + threads - 1) / threads), threads, 0, c10::cuda::getCurrentCUDAStream()>>>(
        g.data_ptr<float>(), ws.contiguous().data_ptr<float>(), out.data_ptr<float>(), (int)K, P);
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return out;
}

}  // namespace plenoci
