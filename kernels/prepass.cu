// Per-Gaussian activations and per-camera parameters for the CUDA pre-pass, one launch each (they were ~40 small
// PyTorch ops, 0.5-0.8 ms of launch overhead per render at 200k-1M Gaussians). Wrapper:
// plenoci_ns/render/gsplat_prepass.py (_activations, camera_params); PyTorch twins beside them there
// (_activations_torch, camera_params_torch) and in intersect.py (quat_to_rotmat).
//   activations: q = quat / |quat| (wxyz), s = exp(log_scale) + eps, opacity = sigmoid(logit), M = S^-1 R^T (row-major)
//   cameras:     from c2w [C,4,4] (OpenGL axes) and (fx, fy, cx, cy): Rcv = R_gl diag(1,-1,-1), viewmat [C,4,4]
//                (OpenCV world-to-camera), K [C,3,3], cams [C,16] = (Rcv row-major, origin, fx, fy, cx, cy)
#include <cuda_runtime.h>
#include <torch/extension.h>
#include <c10/cuda/CUDAStream.h>
#include <c10/cuda/CUDAException.h>

namespace plenoci {

__global__ void activations_kernel(const int64_t N, const float *__restrict__ quats, const float *__restrict__ logs,
                                   const float *__restrict__ logit, const float eps, float *__restrict__ q_out,
                                   float *__restrict__ s_out, float *__restrict__ op_out, float *__restrict__ M_out) {
    const int64_t n = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
    if (n >= N) return;
    float w = quats[n * 4], x = quats[n * 4 + 1], y = quats[n * 4 + 2], z = quats[n * 4 + 3];
    const float inv = rsqrtf(w * w + x * x + y * y + z * z);
    w *= inv; x *= inv; y *= inv; z *= inv;
    q_out[n * 4] = w; q_out[n * 4 + 1] = x; q_out[n * 4 + 2] = y; q_out[n * 4 + 3] = z;
    const float R[9] = {1.f - 2.f * (y * y + z * z), 2.f * (x * y - w * z), 2.f * (x * z + w * y),
                        2.f * (x * y + w * z), 1.f - 2.f * (x * x + z * z), 2.f * (y * z - w * x),
                        2.f * (x * z - w * y), 2.f * (y * z + w * x), 1.f - 2.f * (x * x + y * y)};
#pragma unroll
    for (int i = 0; i < 3; ++i) {
        const float s = expf(logs[n * 3 + i]) + eps;
        s_out[n * 3 + i] = s;
        const float is = 1.f / s;
#pragma unroll
        for (int j = 0; j < 3; ++j) M_out[n * 9 + i * 3 + j] = R[j * 3 + i] * is;  // (R^T)_ij / s_i
    }
    op_out[n] = 1.f / (1.f + expf(-logit[n]));
}

__global__ void cameras_kernel(const int C, const float *__restrict__ c2w, const float *__restrict__ intr,
                               float *__restrict__ viewmats, float *__restrict__ Ks, float *__restrict__ cams) {
    const int c = blockIdx.x * blockDim.x + threadIdx.x;
    if (c >= C) return;
    const float *T = c2w + c * 16;
    float Rcv[9];
    const float sgn[3] = {1.f, -1.f, -1.f};
#pragma unroll
    for (int i = 0; i < 3; ++i) {
#pragma unroll
        for (int j = 0; j < 3; ++j) Rcv[i * 3 + j] = T[i * 4 + j] * sgn[j];
    }
    const float o[3] = {T[3], T[7], T[11]};
    float *V = viewmats + c * 16;
#pragma unroll
    for (int i = 0; i < 3; ++i) {
        float t = 0.f;
#pragma unroll
        for (int j = 0; j < 3; ++j) { V[i * 4 + j] = Rcv[j * 3 + i]; t -= Rcv[j * 3 + i] * o[j]; }
        V[i * 4 + 3] = t;
    }
    V[12] = 0.f; V[13] = 0.f; V[14] = 0.f; V[15] = 1.f;
    const float fx = intr[c * 4], fy = intr[c * 4 + 1], cx = intr[c * 4 + 2], cy = intr[c * 4 + 3];
    float *K = Ks + c * 9;
    K[0] = fx; K[1] = 0.f; K[2] = cx; K[3] = 0.f; K[4] = fy; K[5] = cy; K[6] = 0.f; K[7] = 0.f; K[8] = 1.f;
    float *P = cams + c * 16;
#pragma unroll
    for (int k = 0; k < 9; ++k) P[k] = Rcv[k];
    P[9] = o[0]; P[10] = o[1]; P[11] = o[2]; P[12] = fx; P[13] = fy; P[14] = cx; P[15] = cy;
}

#define CHECK_F32C(x) TORCH_CHECK((x).is_cuda() && (x).scalar_type() == at::kFloat && (x).is_contiguous(), #x " must be a contiguous float32 CUDA tensor")

std::vector<torch::Tensor> gaussian_activations(torch::Tensor quats, torch::Tensor log_scales, torch::Tensor logits,
                                                double eps) {
    CHECK_F32C(quats); CHECK_F32C(log_scales); CHECK_F32C(logits);
    const int64_t N = quats.size(0);
    TORCH_CHECK(quats.numel() == N * 4 && log_scales.numel() == N * 3 && logits.numel() == N, "shapes [N,4], [N,3], [N]");
    auto q = torch::empty({N, 4}, quats.options());
    auto s = torch::empty({N, 3}, quats.options());
    auto op = torch::empty({N}, quats.options());
    auto M = torch::empty({N, 9}, quats.options());
    if (N == 0) return {q, s, op, M};
    const int threads = 256;
    activations_kernel<<<(unsigned)((N + threads - 1) / threads), threads, 0, c10::cuda::getCurrentCUDAStream()>>>(
        N, quats.data_ptr<float>(), log_scales.data_ptr<float>(), logits.data_ptr<float>(), (float)eps,
        q.data_ptr<float>(), s.data_ptr<float>(), op.data_ptr<float>(), M.data_ptr<float>());
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return {q, s, op, M};
}

std::vector<torch::Tensor> camera_params(torch::Tensor c2w, torch::Tensor intr) {
    CHECK_F32C(c2w); CHECK_F32C(intr);
    const int64_t C = c2w.size(0);
    TORCH_CHECK(c2w.numel() == C * 16 && intr.numel() == C * 4, "c2w [C,4,4], intr [C,4]");
    auto viewmats = torch::empty({C, 4, 4}, c2w.options());
    auto Ks = torch::empty({C, 3, 3}, c2w.options());
    auto cams = torch::empty({C, 16}, c2w.options());
    if (C == 0) return {viewmats, Ks, cams};
    cameras_kernel<<<(unsigned)((C + 63) / 64), 64, 0, c10::cuda::getCurrentCUDAStream()>>>(
        (int)C, c2w.data_ptr<float>(), intr.data_ptr<float>(), viewmats.data_ptr<float>(), Ks.data_ptr<float>(),
        cams.data_ptr<float>());
    C10_CUDA_KERNEL_LAUNCH_CHECK();
    return {viewmats, Ks, cams};
}

}  // namespace plenoci
